"""One SIL run with processes stopped mid-episode: the runner of test_sil_disturbed.py.

    python -m tests.sil.disturbed_run RUN POLICY_DIR FIRMWARE OUT --stop none|harness|firmware
        [--points 0:40,1:80] [--episodes 3] [--steps 120] [--realtime]

Before the firmware tier's step S of episode E (each E:S of --points), the harness stops itself
(--stop harness) or the firmware process (--stop firmware) with SIGSTOP; a separate process sends
SIGCONT 2 s later. The harness is a child of the test, not of a shell, so no job control sees
the stop. Writes OUT/summary.json (the harness) and OUT/disturbances.json (what was stopped).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from sim.sil.harness import SilConfig, run_sil
from sim.sil.report import verdict

STOP_S = 2


def resume_later(pid: int) -> None:
    subprocess.Popen(["sh", "-c", f"sleep {STOP_S}; kill -CONT {pid}"], start_new_session=True)


def main() -> int:
    ap = argparse.ArgumentParser()
    for name in ("run", "policy_dir", "firmware", "out"):
        ap.add_argument(name, type=Path)
    ap.add_argument("--stop", choices=("none", "harness", "firmware"), default="none")
    ap.add_argument("--points", default="0:40,1:80,2:20")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--realtime", action="store_true",
                    help="real-time mode, with a 1.5 s watchdog and a 30 s answer deadline: "
                    "only a stop longer than any load stall trips it")
    a = ap.parse_args()
    points = {tuple(int(v) for v in p.split(":")) for p in a.points.split(",")}
    done = []

    def on_step(tier, episode: int, step: int) -> None:
        if a.stop == "none" or tier.name != "firmware" or (episode, step) not in points:
            return
        pid = os.getpid() if a.stop == "harness" else tier.process.pid
        t0 = time.monotonic()
        resume_later(pid)
        os.kill(pid, signal.SIGSTOP)  # the harness stops right here until the SIGCONT
        done.append({"stopped": a.stop, "episode": episode, "step": step,
                     "harness_paused_s": round(time.monotonic() - t0, 3)})

    cfg = SilConfig(run_dir=a.run, policy_dir=a.policy_dir, firmware=a.firmware,
                    episodes=a.episodes, episode_steps=a.steps, out=a.out,
                    lockstep=not a.realtime, on_step=on_step,
                    firmware_timeout_ms=1500 if a.realtime else None,
                    answer_timeout_s=30.0 if a.realtime else None)
    _, rows = run_sil(cfg)
    (a.out / "disturbances.json").write_text(json.dumps(done, indent=1))
    return 1 if verdict(rows) else 0


if __name__ == "__main__":
    sys.exit(main())
