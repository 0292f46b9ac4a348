import os

# Tests run on the CPU with two XLA devices so that sharding paths are exercised.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_NUM_CPU_DEVICES", "2")
