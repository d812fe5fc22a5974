"""python -m sim.sil: fly a run's policy in MuJoCo as torch, in-process C and firmware over CAN.

    python -m sim.sil runs/<name> --policy-dir build/export/<name> \\
        --firmware build/firmware/<name>/host/firmware [--episodes 20] [--out build/sil/<name>]
    ... --bench        also check the issue's targets (exit 1 when one fails)
    ... --faults       also run the fault-injection scenarios
    ... --no-spawn --interface slcan --channel /dev/ttyACM0@115200 --bitrate 500000
                       talk to a real board instead of starting the host firmware
    ... --tiers c,pil --pil-elf build/firmware/<name>/m4/firmware.elf
                       processor in the loop: the Cortex-M4F ELF under emulation (make pil)

``make sil`` / ``make bench-sil`` run this with RUN's export and host firmware.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sim.sil.harness import ALL_TIERS, TIERS, SilConfig, fault_report, run_sil
from sim.sil.link import BusSpec, SilTimeout
from sim.sil.report import check_targets, table


def parse(argv: list[str]) -> tuple[SilConfig, argparse.Namespace]:
    ap = argparse.ArgumentParser(prog="python -m sim.sil", description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="run directory (runs/<name>) with actor.pt")
    ap.add_argument("--policy-dir", type=Path, required=True, help="the run's C export")
    ap.add_argument("--firmware", type=Path, help="host firmware binary to start")
    ap.add_argument("--no-spawn", action="store_true", help="a board is already on the bus")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--episode-steps", type=int, help="default: the system's episode length")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tiers", default=",".join(TIERS), help="comma-separated subset of "
                    + ",".join(ALL_TIERS))
    ap.add_argument("--pil-elf", type=Path, help="Cortex-M4F firmware.elf for the pil tier")
    ap.add_argument("--interface", default="slcan", help="python-can interface (slcan, socketcan)")
    ap.add_argument("--channel", help="python-can channel (default: the spawned firmware's)")
    ap.add_argument("--bitrate", type=int, help="bitrate of a real adapter")
    ap.add_argument("--timeout-ms", type=int, default=500, help="firmware watchdog in SIL")
    ap.add_argument("--answer-timeout", type=float, default=1.0, help="seconds per answer")
    ap.add_argument("--out", type=Path, help="summary.json, can.blf, trajectories.png go here")
    ap.add_argument("--bench", action="store_true", help="check the targets, exit 1 on failure")
    ap.add_argument("--faults", action="store_true", help="run the fault-injection scenarios")
    a = ap.parse_args(argv)
    if a.firmware is None and not a.no_spawn and "firmware" in a.tiers:
        ap.error("give --firmware BIN (make firmware builds it) or --no-spawn with --channel")
    cfg = SilConfig(run_dir=a.run, policy_dir=a.policy_dir,
                    firmware=None if a.no_spawn else a.firmware, episodes=a.episodes,
                    episode_steps=a.episode_steps, seed=a.seed, tiers=tuple(a.tiers.split(",")),
                    bus=BusSpec(a.interface, a.channel, a.bitrate),
                    firmware_timeout_ms=a.timeout_ms, answer_timeout_s=a.answer_timeout,
                    out=a.out, pil_elf=a.pil_elf)
    return cfg, a


def main(argv: list[str] | None = None) -> int:
    cfg, args = parse(sys.argv[1:] if argv is None else argv)
    try:
        runs, rows = run_sil(cfg)
    except (SilTimeout, FileNotFoundError, RuntimeError, ValueError, OSError) as exc:
        print(f"sil: {exc}", file=sys.stderr)
        return 2
    print(f"SIL of {cfg.run_dir} ({cfg.episodes} episodes, seed {cfg.seed}, noise off, state "
          "quantised as on the CAN link for every tier)")
    print(table(rows))
    fw = next((r for r in rows if r.name == "firmware"), None)
    if fw is not None:
        lat = fw.latency_us
        print(f"firmware round trip (3 frames out, 2 back): p50 {lat['p50']:.0f} us, p90 "
              f"{lat['p90']:.0f} us, p99 {lat['p99']:.0f} us, max {lat['max']:.0f} us")
        print(f"frames: {fw.frames}")
    pil = next((r for r in rows if r.name == "pil"), None)
    if pil is not None:
        from sim.sil.pil import report_lines

        print("\n".join(report_lines(pil.pil, cfg.policy_dir)))
    if cfg.out is not None:
        print(f"wrote {cfg.out}/summary.json, trajectories.png"
              + (", can.blf" if "firmware" in cfg.tiers else ""))
    status = 0
    if pil is not None and pil.c_bit_mismatches:
        print(f"pil: {pil.c_bit_mismatches} steps differ from the in-process C", file=sys.stderr)
        status = 1
    if args.faults:
        outcomes = fault_report(cfg)
        print("\nfault injection (firmware watchdog 50 ms):")
        for o in outcomes:
            print(f"  {'ok ' if o.ok else 'BAD'} {o.name:20s} expected: {o.expected}\n"
                  f"      observed: {o.observed}")
        status |= not all(o.ok for o in outcomes)
    if args.bench:
        fails = check_targets(rows)
        print("\ntargets: " + ("all met" if not fails else "FAILED\n  " + "\n  ".join(fails)))
        status |= bool(fails)
    return int(status)


if __name__ == "__main__":
    sys.exit(main())
