"""The int8 C equals the numpy reference bit for bit on the emulated Cortex-M0+ (no FPU: soft
float for the input and output stages) and Cortex-M4F (hard float), and costs what it costs."""
from pathlib import Path

import numpy as np
import pytest

from export import int8_cost, quantize as qz
from export.int8_cost import random_network
from export.measure.emulate import SCRATCH, Machine
from export.measure.target import TARGETS

def arm_image(tmp_path: Path, q: qz.QuantizedNetwork, target: str) -> Path:
    """The host test's C (t_run, t_run_q) linked into a bare image for ``target``."""
    return int8_cost.arm_image(tmp_path / target, int8_cost.int8_source(q), target,
                               "(entry_t)t_run, (entry_t)t_run_q")


@pytest.mark.slow
@pytest.mark.parametrize("target", ["cortex-m0plus", "cortex-m4f"])
@pytest.mark.parametrize("sizes", [[12, 32, 32, 4], [7, 13, 5, 3]])  # groups of four, remainders
def test_emulated_arm_equals_the_reference(tmp_path, target, sizes):
    net = random_network(sizes, "elu")
    rng = np.random.default_rng(7)
    st = net.input_stage
    n_in, n_out = sizes[0], sizes[-1]
    q = qz.quantize(net, qz.calibrate(net, st.mean + rng.normal(size=(500, n_in)) / st.inv_std))
    m = Machine(arm_image(tmp_path, q, target), TARGETS[target])
    n = 64
    qin = rng.integers(-128, 128, size=(n, n_in)).astype(np.int8)
    qin[0], qin[1] = -128, 127
    m.uc.mem_write(SCRATCH, qin.tobytes())
    out_at = SCRATCH + 0x4000
    m.call("t_run_q", SCRATCH, out_at, n)
    got = np.frombuffer(bytes(m.uc.mem_read(out_at, 4 * n * n_out)), dtype="<i4").reshape(n, n_out)
    np.testing.assert_array_equal(got, q.forward_int(qin.astype(np.int64)))
    x = np.concatenate([st.mean + rng.normal(size=(n - 8, n_in)) / st.inv_std,
                        st.mean + 50 * rng.normal(size=(8, n_in)) / st.inv_std]).astype(np.float32)
    m.write_floats(SCRATCH, x.ravel())
    m.call("t_run", SCRATCH, out_at, n)
    got = m.read_floats(out_at, n * n_out).reshape(n, n_out)
    np.testing.assert_array_equal(got.view(np.uint32), q.forward(x).view(np.uint32))
