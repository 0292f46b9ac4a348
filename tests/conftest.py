import os

# Tests run on the CPU with two XLA devices so that sharding paths are exercised.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_NUM_CPU_DEVICES", "2")
# No persistent compilation cache (experiments.cli.use_compilation_cache): tests write only under tmp_path.
os.environ.setdefault("AODJAX_COMPILE_CACHE", "")
