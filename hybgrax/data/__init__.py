"""Datasets: Jacquard/Cornell readers and writers, patch cropping, labelled patch shards.

* ``hybgrax.data.jacquard``: Jacquard's layout and reader (``Intrinsics``, ``Grasps``);
  ``hybgrax.data.jacquard_writer``: its writer.
* ``hybgrax.data.cornell``: Cornell's layout (reader).
* ``hybgrax.data.patches``: 64×64 RGB / depth / mask patches at grasp centres, weak labels.
* ``hybgrax.data.shards``: labelled patch sets on disk (one ``.npy`` per field per shard,
  memory-mappable) with a manifest, and a batch loader.
* ``hybgrax.data.synth``: pybullet scenes written in Jacquard's layout (imports pybullet).

Only the Jacquard names are imported here; import the other modules directly (they pull in
JAX or pybullet).
"""

from hybgrax.data.jacquard import (Intrinsics, DatasetFormatError, Grasps, JacquardSample,
                                   SampleRef, read_sample, scan)
from hybgrax.data.jacquard_writer import sample_complete, write_camera, write_sample

__all__ = ["Intrinsics", "DatasetFormatError", "Grasps", "JacquardSample", "SampleRef",
           "read_sample", "sample_complete", "scan", "write_camera", "write_sample"]
