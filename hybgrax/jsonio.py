"""Strict JSON lines: the one writer of every ``--json`` output, metrics log and records file.

Python's ``json.dumps`` writes NaN and ±Infinity as bare words, which RFC 8259 forbids and
strict readers (``jq``, JavaScript's ``JSON.parse``, Rust's serde) refuse. Here they become
``null`` with a warning naming the field, so one undefined figure neither corrupts a file nor
aborts the run that produced it.
"""

from __future__ import annotations


def json_line(obj, **kwargs) -> str:
    """``obj`` as one line of strict JSON (RFC 8259: no NaN, no ±Infinity), which every
    ``--json`` output, training metrics log and trial-records file goes through. A non-finite
    float becomes ``null`` and a warning names where it was: ``json.dumps`` would write
    ``NaN``, which strict parsers refuse, and raising instead would lose a long run's results
    for one undefined figure. NumPy scalars and arrays become Python numbers and lists.
    ``kwargs`` go to ``json.dumps`` (e.g. ``sort_keys``)."""
    import json
    import math
    import warnings

    import numpy as np

    where = []

    def clean(x, path):
        if isinstance(x, (np.generic, np.ndarray)):
            x = x.tolist()
        if isinstance(x, float) and not math.isfinite(x):
            where.append(f"{path or 'the value'} ({x})")
            return None
        if isinstance(x, dict):
            return {k: clean(v, f"{path}.{k}" if path else str(k)) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(x)]
        return x

    out = json.dumps(clean(obj, ""), allow_nan=False, **kwargs)
    if where:
        warnings.warn(f"not a finite number, written as null: {', '.join(where)}",
                      stacklevel=2)
    return out
