import atexit
import os
import shutil
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))  # tests/reference.py

# The CLI keeps a persistent compilation cache (``hybgrax.cli.compile_cache``, by default in
# ~/.cache). The tests give it a folder of their own that starts empty every run and is
# removed after it: nothing is read from or left in the user's cache, and the CLI processes
# the tests start share what one another compiled. A cache the user set is left alone.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="hybgrax-test-jaxcache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
