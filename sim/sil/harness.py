"""Set up the three tiers for a run, fly them on identical seeded initial states, summarise."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

from sim.sil import loop, report
from sim.sil.link import BusSpec, FirmwareProcess, Link
from sim.sil.tiers import CTier, FirmwareTier, TorchTier, load_c_policy, load_torch_policy
from plants.systems import get_system

TIERS = ("torch", "c", "firmware")
"""the tiers a plain run flies"""
ALL_TIERS = TIERS + ("pil",)
"""pil: the Cortex-M4F ELF under emulation (sim/sil/pil.py, make pil)"""


@dataclass
class SilConfig:
    run_dir: Path
    policy_dir: Path
    """the export of the run (python -m export RUN --out DIR)"""
    firmware: Path | None = None
    """host firmware binary to start; None with --no-spawn (a real board on the bus)"""
    episodes: int = 20
    episode_steps: int | None = None
    """None: the system's default episode length"""
    seed: int = 0
    tiers: tuple[str, ...] = TIERS
    bus: BusSpec = field(default_factory=BusSpec)
    firmware_timeout_ms: int = 500
    """the firmware's state watchdog in SIL. Lockstep runs at 10-100x real time on a shared
    machine, where a pause of the *simulator* (not of the plant) can exceed the 50 ms a real
    board would use; the watchdog itself is tested with 50 ms (tests/sil, tests/firmware)."""
    answer_timeout_s: float = 1.0
    """wall-clock limit for each answer of the firmware before the harness fails loudly"""
    out: Path | None = None
    """folder for summary.json, the CAN log (can.blf) and trajectories.png"""
    pil_elf: Path | None = None
    """the Cortex-M4F firmware.elf the pil tier runs (make firmware-m4 builds it)"""


def open_firmware_tier(cfg: SilConfig, log_path: Path | None) -> FirmwareTier:
    process = None
    if cfg.firmware is not None:
        process = FirmwareProcess(cfg.firmware, timeout_ms=cfg.firmware_timeout_ms,
                                  socketcan=cfg.bus.channel if cfg.bus.interface == "socketcan"
                                  else None)
    try:
        link = Link.open(cfg.bus, process, log_path=log_path,
                         answer_timeout_s=cfg.answer_timeout_s)
    except Exception:
        if process is not None:
            process.close()
        raise
    return FirmwareTier(link, process=process)


def run_sil(cfg: SilConfig):
    """(runs, summaries); writes summary.json, can.blf and trajectories.png into cfg.out."""
    torch_policy = load_torch_policy(cfg.run_dir)
    system = torch_policy.system
    cpolicy = load_c_policy(cfg.policy_dir)
    steps = cfg.episode_steps or int(round(system.default_episode_seconds / system.control_dt()))
    initials = loop.initial_states(system, cfg.episodes, cfg.seed)
    if cfg.out is not None:
        cfg.out.mkdir(parents=True, exist_ok=True)
    runs: dict[str, loop.TierRun] = {}
    references = {}
    """a tier's bit reference where it is not the plain in-process C"""
    for name in cfg.tiers:
        if name == "torch":
            tier = TorchTier(torch_policy)
        elif name == "c":
            tier = CTier(load_c_policy(cfg.policy_dir))
        elif name == "firmware":
            tier = open_firmware_tier(cfg, cfg.out / "can.blf" if cfg.out else None)
        elif name == "pil":
            from sim.sil.pil import PilTier, fma_reference

            if cfg.pil_elf is None:
                raise ValueError("the pil tier needs --pil-elf (make firmware-m4 builds it)")
            references["pil"] = fma_reference(cfg.policy_dir)
            tier = PilTier(cfg.pil_elf, system.control_dt())
        else:
            raise ValueError(f"unknown tier {name!r}; choose from {ALL_TIERS}")
        try:
            runs[name] = loop.run_tier(tier, system, initials, steps)
            if name == "firmware":
                runs[name].extra["frames"] = {
                    "sent": dict(tier.link.stats.sent), "received": dict(tier.link.stats.received),
                    "rejected": dict(tier.link.stats.rejected),
                    "firmware_status": tier.link.last_status}
            if name == "pil":
                runs[name].extra["pil"] = tier.summary()
                runs[name].extra["pil_steps"] = tier.stats  # per step, not in summary.json
        finally:
            tier.close()
    if "pil" in runs:
        runs["pil"].extra["pil"]["c_bit_mismatches_plain_host_c"] = loop.c_mismatches(
            runs["pil"], cpolicy)
    rows = report.summarize(runs, system, torch_policy, cpolicy, references)
    if cfg.out is not None:
        (cfg.out / "summary.json").write_text(json.dumps(
            {"run": str(cfg.run_dir), "episodes": cfg.episodes, "episode_steps": steps,
             "seed": cfg.seed, "tiers": [asdict(r) for r in rows]}, indent=2, default=float) + "\n")
        report.plot_episode(runs, system, 0, cfg.out / "trajectories.png")
    return runs, rows


def fault_report(cfg: SilConfig, timeout_ms: int = 50):
    """Run the fault-injection scenarios against a firmware with the given watchdog."""
    from sim.sil.faults import run_scenarios

    cfg = SilConfig(**{**cfg.__dict__, "firmware_timeout_ms": timeout_ms})
    tier = open_firmware_tier(cfg, cfg.out / "faults.blf" if cfg.out else None)
    try:
        return run_scenarios(tier, timeout_ms / 1000)
    finally:
        tier.close()


__all__ = ["SilConfig", "run_sil", "fault_report", "get_system"]
