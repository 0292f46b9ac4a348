import atexit
import os
import shutil
import tempfile

# Tests run on the CPU with two XLA devices so that sharding paths are exercised.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_NUM_CPU_DEVICES", "2")
# Not the project's compilation cache (.cache/xla): a set JAX_COMPILATION_CACHE_DIR comes first in
# experiments.cli.use_compilation_cache, so the session has one of its own, in a folder removed at exit.
# Tests that compile a program again (a trainer at another chunk count, a CLI run in a subprocess, which
# inherits the variable) read it from there.
if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="aodjax-tests-xla-")
    atexit.register(shutil.rmtree, os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
