"""A sweep sharded over two local processes (jax.distributed on 127.0.0.1, gloo CPU collectives, one
XLA CPU device each) gives the runs of the same sweep in one process."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).parent / "distributed_sweep.py"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_process_sweep_equals_the_one_process_sweep(tmp_path):
    root = str(SCRIPT.parents[1])       # this checkout's aodjax, whatever the installed one
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_NUM_CPU_DEVICES": "1",
           "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    coordinator = f"127.0.0.1:{free_port()}"
    processes = [subprocess.Popen([sys.executable, str(SCRIPT), str(tmp_path / "two.npz"), "--coordinator",
                                   coordinator, "--num-processes", "2", "--process-id", str(i)],
                                  env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                 for i in range(2)]
    single = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "one.npz")], env=env,
                            capture_output=True, text=True, timeout=300)
    outputs = [p.communicate(timeout=300)[0] for p in processes]
    assert all(p.returncode == 0 for p in processes), "\n".join(o[-2000:] for o in outputs)
    assert single.returncode == 0, single.stderr[-2000:]
    two, one = np.load(tmp_path / "two.npz"), np.load(tmp_path / "one.npz")
    assert (int(two["processes"]), int(two["devices"]), int(two["local_devices"])) == (2, 2, 1)
    assert (int(one["processes"]), int(one["devices"])) == (1, 1)
    for name in ("w", "loss", "error"):
        assert two[name].shape == one[name].shape and two[name].shape[0] == 6
        np.testing.assert_allclose(two[name], one[name], rtol=1e-6, atol=1e-7)
