"""The pil tier: the Cortex-M4F firmware.elf of make firmware-m4, unmodified, under unicorn with
the bxCAN register model, flown in the SIL loop against the in-process C."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from firmware.codec import Codec, Fault, Mode
from plants.systems import get_system
from sim.sil.harness import SilConfig, run_sil
from sim.sil.pil import PilTier, _message
from tests.firmware.conftest import make


@pytest.fixture(scope="module")
def pil_elf(sil_export, tmp_path_factory):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    build = tmp_path_factory.mktemp("pil_fw")
    make("firmware-m4", POLICY_DIR=str(sil_export), FW_BUILD=str(build))
    return build / sil_export.name / "m4/firmware.elf"


def test_pil_flies_bit_identical_to_c(sil_run_dir, sil_export, pil_elf, tmp_path):
    """Three short episodes: every pil command equals the in-process C (with the M4F's fused
    multiply-adds) bit for bit, no fault; each step's figures are plausible: a firmware step
    (three CRC-checked frames, the policy, two answers) runs policy_step's own instructions
    (counted on the same ELF by export.emulate, same state) plus a frame-handling share of
    2,000 to 8,000 (about 4,000: the bitwise CRC-8 of five frames), the cycle estimate is at
    least one cycle per instruction, the deepest stack seen lies within GCC's static worst
    case, and exactly the answers the protocol asks for left the mailboxes."""
    episodes, steps = 3, 120
    cfg = SilConfig(run_dir=sil_run_dir, policy_dir=sil_export, episodes=episodes,
                    episode_steps=steps, tiers=("c", "pil"), pil_elf=pil_elf, out=tmp_path)
    runs, rows = run_sil(cfg)
    pil = next(r for r in rows if r.name == "pil")
    assert pil.c_bit_mismatches == 0
    assert all(not e.faults.any() for e in runs["pil"].episodes)
    s = pil.pil
    assert s["steps"] == pil.steps
    per_step = runs["pil"].extra["pil_steps"].instructions
    episode = runs["pil"].episodes[0]
    scale = float(get_system("cartpole").action_scale[0])
    own = policy_step_instructions(pil_elf, episode.inputs[:20], episode.prev_actions(scale)[:20])
    overhead = np.asarray(per_step[: len(own)]) - own
    assert 2_000 < overhead.min() and overhead.max() < 8_000, overhead
    assert s["cycles_estimate"]["low_min"] >= s["instructions"]["min"]
    bound = json.loads((pil_elf.parent / "report.json").read_text())["stack_worst_bytes"]
    assert 0 < s["stack_bytes_max"] <= bound
    assert s["frames_dropped"] == {"not_accepted": 0, "overrun": 0, "not_on_bus": 0}
    assert s["frames_sent"] == 2 * pil.steps + 2 * episodes  # per step 2, enable/disable 1 each
    assert s["bitrate"] == 500_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [t["name"] for t in summary["tiers"]] == ["c", "pil"]


def policy_step_instructions(elf, states, prev_actions) -> np.ndarray:
    """policy_step alone on the firmware ELF (export.emulate, the export report's method)."""
    from export.measure.emulate import SCRATCH, Machine
    from export.measure.target import TARGETS

    m = Machine(elf, TARGETS["cortex-m4f"])
    counts = []
    for state, prev in zip(states, prev_actions):
        m.write_floats(SCRATCH, [prev])
        m.write_floats(SCRATCH + 0x40, state)
        counts.append(m.call("policy_step", SCRATCH, SCRATCH + 0x40, SCRATCH + 0x80).instructions)
    return np.asarray(counts)


def test_pil_watchdog_counts_simulated_time(pil_elf):
    """The firmware's clock is simulated time: after enable, 49 ms without a state pass
    quietly; 2 ms more and the 50 ms watchdog sends the safe action with TIMEOUT and goes to
    FAULT, at the same simulated instant on every run."""
    tier = PilTier(pil_elf, 1 / 60)
    tier.reset()
    codec = Codec()
    sent, _ = tier.board.step([], 0.049)
    assert sent == []
    sent, _ = tier.board.step([], 0.002)
    decoded = {d.name: d.signals for d in (codec.decode(_message(f)) for f in sent)}
    assert decoded["FW_ACTION"]["FAULTS"] & Fault.TIMEOUT
    assert np.float32(decoded["FW_ACTION"]["FORCE"]) == 0.0
    assert decoded["FW_STATUS"]["MODE"] == Mode.FAULT


TINY_FIRMWARE = r"""
/* A stand-in with the port's shape (main polling fw_poll), for the board model's refusals. */
extern unsigned int _estack;
void Reset_Handler(void);
__attribute__((noinline)) int main(void);  /* separate files in the port: never inlined */
__attribute__((noinline)) unsigned int fw_poll(void);
__attribute__((section(".isr_vector"), used)) static void (*const vectors[2])(void) = {
    (void (*)(void))&_estack, Reset_Handler};
volatile unsigned int sink;

__attribute__((noinline)) unsigned int fw_poll(void)
{
#if defined(TOUCH_UNMODELLED)
    sink = *(volatile unsigned int *)0x40006C00u; /* beside bxCAN2: nothing there */
#elif defined(SPIN)
    while (sink != 1u) { /* never true at run time, but not a provable noreturn */
        sink = 2u;
    }
#endif
    return sink;
}

int main(void)
{
    for (;;) {
        (void)fw_poll();
    }
}

void Reset_Handler(void)
{
    (void)main();
}
"""


@pytest.mark.parametrize("variant, message", [
    ("TOUCH_UNMODELLED", "unmodelled peripheral address 0x40006C00"),
    ("SPIN", "did not return to the poll loop"),
    ("NOTHING", "board bring-up incomplete: FPU not enabled"),
])
def test_board_refuses_what_it_does_not_model(tmp_path, variant, message):
    """A firmware that touches an unmodelled peripheral, never returns to its poll loop, or
    skips the bring-up (FPU, CAN clock, pins, bxCAN normal mode) stops the PIL with one line
    naming it, instead of flying on a board that is not there."""
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    from tests.firmware.conftest import ROOT
    import subprocess

    from sim.sil.pil import Board, PilError

    (tmp_path / "tiny.c").write_text(TINY_FIRMWARE)
    elf = tmp_path / "tiny.elf"
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m4", "-mthumb", "-O2", f"-D{variant}",
                    "-nostartfiles", "-nostdlib", "-T",
                    str(ROOT / "firmware/ports/m4/stm32f405.ld"), str(tmp_path / "tiny.c"),
                    "-o", str(elf)], check=True, capture_output=True)
    with pytest.raises(PilError, match=message):
        Board(elf).boot()


def test_the_rcc_model_follows_the_pll_and_the_clock_switch():
    """RM0090 6.3: PLLRDY follows PLLON, CFGR.SWS follows SW only once the PLL is ready, the
    prescalers set HCLK and APB1; a switch to 168 MHz with too few flash wait states, the HSE,
    and a PLL reconfigured while running are refused in one line."""
    from sim.sil.pil import PilError, _Rcc

    acr = [0]
    rcc = _Rcc(lambda: acr[0])
    assert rcc.hclk() == rcc.apb1() == 16_000_000
    rcc.write(0x04, 16 | (336 << 6) | (7 << 24))      # M 16, N 336, P 2 (PLLP = 0)
    rcc.write(0x08, (5 << 10) | 2)                     # APB1 /4, SW = PLL before it runs
    assert (rcc.read(0x08) >> 2) & 3 == 0 and rcc.apb1() == 4_000_000
    rcc.write(0x00, rcc.read(0x00) | (1 << 24))
    assert rcc.read(0x00) & (1 << 25)                  # PLLRDY
    with pytest.raises(PilError, match="0 flash wait states"):
        rcc.write(0x08, (5 << 10) | 2)
    acr[0] = 5
    rcc.write(0x08, (5 << 10) | 2)
    assert (rcc.read(0x08) >> 2) & 3 == 2
    assert rcc.hclk() == 168_000_000 and rcc.apb1() == 42_000_000
    with pytest.raises(PilError, match="while the PLL is on"):
        rcc.write(0x04, 8 | (336 << 6))
    with pytest.raises(PilError, match="HSE"):
        rcc.write(0x00, rcc.read(0x00) | (1 << 16))
    with pytest.raises(PilError, match="APB1 at 84 MHz"):
        rcc.write(0x08, (4 << 10) | 2)
