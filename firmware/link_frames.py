"""The frame format every link shares: signed 24-bit state signals at 2^-16, two per 8-byte
frame with SEQ8 and CRC, SIM_COMMAND and SIM_STEP; rendered from common/templates/firmware/.

``firmware.link_policy`` (policy-action frames) and ``firmware.link_actuators`` (an actuator
protocol's buses plus node frames) build their DBC and link table on these pieces.
"""
from __future__ import annotations

from common.templates import render

COMMAND_ID = 0x010
SIGNALS_PER_FRAME, SIGNAL_BITS = 2, 24
SCALE_TEXT = "1.52587890625E-05"  # 2^-16 as the DBC writes it
RAW_NA = -(1 << 23)


def num(v: float) -> str:
    """A number as the DBC writes it."""
    return f"{v:g}"


def raw_range(low: float, high: float) -> tuple[int, int]:
    """A signal's range as raw values at 2^-16."""
    return round(low * 2**16), round(high * 2**16)


def signal_byte(k: int) -> int:
    """First byte of the ``k``-th signal of a state frame."""
    return k * SIGNAL_BITS // 8


def state_frame(fid: int, name: str, sender: str, signals: list[tuple[str, float, float, str]]) -> str:
    """One state frame's BO_ block: ``signals`` as (DBC name, low, high, unit), then SEQ8, CRC."""
    rows = "".join(render("firmware/rows/state_signal.dbc.in", sig=sig, start=k * SIGNAL_BITS,
                          bits=SIGNAL_BITS, scale=SCALE_TEXT, low=num(lo), high=num(hi), unit=unit)
                   for k, (sig, lo, hi, unit) in enumerate(signals))
    return render("firmware/rows/state_frame.dbc.in", id=fid, frame_name=name, sender=sender, signals=rows)


def signal_comment(fid: int, name: str, meaning: str, low: float, high: float, unit: str) -> str:
    return render("firmware/rows/signal_comment.dbc.in", id=fid, sig=name, meaning=meaning,
                  low=num(low), high=num(high), unit=f" {unit}" if unit else "")


def common_blocks(step_id: int) -> dict[str, str]:
    """The SIM_COMMAND and SIM_STEP blocks (and their ids) every link's DBC template takes."""
    return {"command_id": COMMAND_ID, "step_id": step_id,
            "sim_command": render("firmware/sim_command.dbc.in", command_id=COMMAND_ID),
            "sim_step": render("firmware/sim_step.dbc.in", step_id=step_id)}


def c_rows(rows: list[str]) -> str:
    """Rendered initialiser rows (one line each) as the body of a C macro."""
    return ", \\\n".join(r.rstrip("\n") for r in rows)


def timing(link) -> dict[str, int]:
    """The link table's period and watchdog (``plants.link.resolve_link`` filled them in)."""
    return {"period_us": link.control_period_us, "watchdog_us": link.watchdog_us,
            "watchdog_periods": link.watchdog_periods}
