"""Replay the attacks of issue 20 (items 1-15) plus a few more against the current code.

Not collected by pytest (no test_ prefix). Run from the repository root:

    PYTHONPATH=$PWD .venv/bin/python tests/attacks/replay_issue20.py [ITEM ...]

Everything is written under /tmp/replay/ (work folder) and runs/rp-*, build/{export,firmware}/rp-*
(ignored). Prints one row per attack: item, what was done, PASS or FAIL with what happened.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PY = str(ROOT / ".venv" / "bin" / "python")
W = Path("/tmp/replay/work")
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
ENV.pop("TINYPOLICY_DEBUG", None)
ROWS: list[tuple[str, str, str]] = []


def sh(cmd, timeout=600, cwd=ROOT, env=ENV, shell=False):
    t = time.monotonic()
    p = subprocess.run(cmd, cwd=cwd, env=env, shell=shell, capture_output=True, text=True,
                       timeout=timeout)
    return p.returncode, p.stdout, p.stderr, time.monotonic() - t


def lines(*texts) -> list[str]:
    return [ln for t in texts for ln in t.splitlines() if ln.strip()]


def row(item, what, ok, detail=""):
    res = "PASS" if ok else "FAIL"
    ROWS.append((item, what, f"{res} {detail}".strip()))
    print(f"{item:5} | {what} | {res} {detail}", flush=True)


def one_line_refusal(rc, out, err):
    ls = lines(out, err)
    return rc != 0 and len(ls) == 1 and "Traceback" not in err, (ls[-1][:160] if ls else "")


def py(*args, timeout=600):
    return sh([PY, *map(str, args)], timeout=timeout)


# -- fixtures ---------------------------------------------------------------------------------
def fresh_run(name, seed=0) -> Path:
    d = ROOT / "runs" / name
    if d.exists():
        shutil.rmtree(d)
    rc, out, err, _ = py("-c", "import sys; from pathlib import Path; "
                         "from training.untrained_run import make_run; "
                         f"make_run(Path({str(d)!r}), seed={seed})")
    assert rc == 0, err
    return d


def built(name, seed=0, m4=False):
    """runs/<name>, its export build/export/<name> and host firmware (and the M4 ELF)."""
    d = ROOT / "runs" / name
    if not (d / "actor.pt").exists():
        fresh_run(name, seed)
    targets = ["firmware"] + (["firmware-m4"] if m4 else [])
    rc, out, err, _ = sh(["make", "-s", *targets, f"RUN=runs/{name}"])
    assert rc == 0, out + err
    return d, ROOT / "build" / "export" / name, ROOT / "build" / "firmware" / name


def zip_fields(path: Path, member_re=r"/data/\d+$"):
    """(offset of the external-attribute field in the central directory, offset of the local
    header's compression-method field, offset of the central directory's one) of the first
    member whose name matches."""
    b = path.read_bytes()
    eocd = b.rfind(b"PK\x05\x06")
    n, cd_off = struct.unpack_from("<H", b, eocd + 10)[0], struct.unpack_from("<I", b, eocd + 16)[0]
    p = cd_off
    for _ in range(n):
        assert b[p:p + 4] == b"PK\x01\x02"
        nlen, xlen, clen = struct.unpack_from("<HHH", b, p + 28)
        local = struct.unpack_from("<I", b, p + 42)[0]
        name = b[p + 46:p + 46 + nlen].decode()
        if re.search(member_re, name):
            return name, p + 38, local + 8, p + 10
        p += 46 + nlen + xlen + clen
    raise LookupError(member_re)


def flipped_copy(src: Path, dst: Path, offset: int, mask: int) -> Path:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    b = bytearray((dst / "actor.pt").read_bytes())
    b[offset] ^= mask
    (dst / "actor.pt").write_bytes(bytes(b))
    return dst


# -- items ------------------------------------------------------------------------------------
def item1():
    src = fresh_run("rp-flip-src")
    clean = W / "flip-clean-export"
    shutil.rmtree(clean, ignore_errors=True)
    assert py("-m", "export", src, "--out", clean, "--quiet", "--no-cost")[0] == 0
    name, ext_attr, local_meth, cd_meth = zip_fields(src / "actor.pt")
    cases = [("dir attr 0x10 @ext_attr", ext_attr, 0x10),
             ("comp method @local hdr", local_meth, 0x08),
             ("comp method @central dir", cd_meth, 0x08)]
    for label, off, mask in cases:
        run = flipped_copy(src, ROOT / "runs" / "rp-flip", off, mask)
        out = W / "flip-export"
        shutil.rmtree(out, ignore_errors=True)
        rc, o, e, _ = py("-m", "export", run, "--out", out, "--quiet", "--no-cost")
        ok, msg = one_line_refusal(rc, o, e)
        if rc == 0:  # accepted: harmless only if the weights are the clean ones
            strip = lambda t: [ln for ln in t.splitlines()
                               if not re.search(r"rp-flip|sha256|[0-9a-f]{16}", ln)]
            same = strip((out / "policy.c").read_text()) == strip((clean / "policy.c").read_text())
            ok, msg = same, f"accepted; policy.c identical to the clean export's: {same}"
        row("1", f"{name.split('/',1)[1]} {label} (off {off}) -> export", ok,
            f"rc={rc} lines={len(lines(o, e))}: {msg}")
        rc, o, e, _ = py("-m", "training.evaluate", run, "--episodes", "5")
        ok, msg = one_line_refusal(rc, o, e)
        if rc == 0:
            ref = py("-m", "training.evaluate", src, "--episodes", "5")[1]
            same = o.splitlines()[1:] == ref.splitlines()[1:]
            ok, msg = same, f"accepted; same result as the clean run: {same}"
        row("1", f"  same flip -> training.evaluate", ok, f"rc={rc}: {msg}")
        rc, o, e, _ = py("-m", "sim.sil", run, "--tiers", "torch", "--episodes", "1",
                         "--policy-dir", clean, "--out", W / "flip-sil")
        ok, msg = one_line_refusal(rc, o, e)
        row("1", f"  same flip -> sim.sil --tiers torch", ok, f"rc={rc}: {msg}")


def item2():
    run, exp, fw = built("rp-a", 0)
    base = ["-m", "sim.sil", run, "--episodes", "1", "--tiers", "torch,c"]
    # the run folder itself
    before = sorted(p.name for p in run.iterdir())
    rc, o, e, t = py(*base, "--out", run)
    after = sorted(p.name for p in run.iterdir())
    ok, msg = one_line_refusal(rc, o, e)
    row("2", "sil --out <the run folder>", ok and before == after, f"rc={rc} {t:.1f}s lost="
        f"{set(before) - set(after) or '-'}: {msg}")
    # a user folder holding a file
    user = W / "userdir"
    shutil.rmtree(user, ignore_errors=True)
    user.mkdir(parents=True)
    (user / "thesis.tex").write_text("precious")
    rc, o, e, t = py(*base, "--out", user)
    ok, msg = one_line_refusal(rc, o, e)
    row("2", "sil --out <user folder with a file>", ok and (user / "thesis.tex").exists(),
        f"rc={rc} {t:.1f}s kept={(user / 'thesis.tex').exists()}: {msg}")
    # a file
    f = W / "a_file.txt"
    f.write_text("precious")
    rc, o, e, t = py(*base, "--out", f)
    ok, msg = one_line_refusal(rc, o, e)
    row("2", "sil --out <a file>", ok and f.read_text() == "precious" and t < 15,
        f"rc={rc} {t:.1f}s: {msg}")
    # a symlink to the user folder
    link = W / "a_link"
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(user)
    rc, o, e, t = py(*base, "--out", link)
    ok, msg = one_line_refusal(rc, o, e)
    row("2", "sil --out <symlink to user folder>", ok and (user / "thesis.tex").exists()
        and link.is_symlink() and t < 15, f"rc={rc} {t:.1f}s: {msg}")
    # a fresh folder: works, and a second run into it (the tool's own) works too
    fresh = W / "sil-fresh"
    shutil.rmtree(fresh, ignore_errors=True)
    rc, o, e, t = py(*base, "--out", fresh)
    rc2, o2, e2, _ = py(*base, "--out", fresh)
    row("2", "sil --out <fresh>, then again into it", rc == 0 and rc2 == 0,
        f"rc={rc},{rc2} {t:.1f}s {lines(e2)[-1:] if rc2 else ''}")


def item3():
    run, exp, fw = built("rp-a", 0, m4=True)
    runb, expb, fwb = built("rp-b", 1, m4=True)
    mix = W / "mix-export"
    shutil.rmtree(mix, ignore_errors=True)
    shutil.copytree(exp, mix)
    for fn in ("policy.c", "policy.h", "policy_vectors.h"):
        shutil.copy(expb / fn, mix / fn)
    rc, o, e, t = py("-m", "sim.sil", run, "--policy-dir", mix, "--tiers", "torch,c",
                     "--episodes", "2", "--out", W / "sil-mix")
    ok, msg = one_line_refusal(rc, o, e)
    row("3", "rp-b's C files under rp-a's export.json -> sil", ok and "policy" in msg,
        f"rc={rc} {t:.1f}s: {msg}")
    # the attacker also rewrites the digests: the SIL must still fail on C-vs-torch (no --bench)
    m = json.loads((mix / "export.json").read_text())
    import hashlib
    for fn in m["files"]:
        m["files"][fn] = hashlib.sha256((mix / fn).read_bytes()).hexdigest()
    (mix / "export.json").write_text(json.dumps(m, indent=2) + "\n")
    rc, o, e, t = py("-m", "sim.sil", run, "--policy-dir", mix, "--tiers", "torch,c",
                     "--episodes", "2", "--out", W / "sil-mix2")
    row("3", "same, files digests recomputed by hand (not export_sha256) -> sil", rc != 0,
        f"rc={rc} {t:.1f}s: {(lines(o, e) or [''])[-1][:160]}")
    # a full reseal (the digests are unkeyed: anyone can recompute them; the actor digest is
    # rp-a's, so this is "a C policy that disagrees with torch"): the SIL verdict must fail
    sys.path.insert(0, str(ROOT))
    from export.manifest import seal
    m = json.loads((mix / "export.json").read_text())
    m.pop("files", None)
    m.pop("export_sha256", None)
    (mix / "export.json").write_text(json.dumps(seal(m, mix), indent=2) + "\n")
    rc, o, e, t = py("-m", "sim.sil", run, "--policy-dir", mix, "--tiers", "torch,c",
                     "--episodes", "3", "--out", W / "sil-mix3")
    row("3", "same, export.json resealed with export.manifest.seal -> sil torch,c (no --bench)",
        rc != 0, f"rc={rc} {t:.1f}s: {' / '.join(lines(o, e)[-3:])[:220]}")
    # the PIL with an ELF built from another export
    rc, o, e, t = py("-m", "sim.sil", run, "--policy-dir", exp, "--tiers", "c,pil",
                     "--pil-elf", fwb / "m4" / "firmware.elf", "--episodes", "1",
                     "--out", W / "sil-pil-mix")
    ok, msg = one_line_refusal(rc, o, e)
    row("3", "PIL with rp-b's firmware.elf for rp-a", ok and t < 20, f"rc={rc} {t:.1f}s: {msg}")
    # and the host firmware of another export
    rc, o, e, t = py("-m", "sim.sil", run, "--policy-dir", exp, "--tiers", "torch,c,firmware",
                     "--firmware", fwb / "host" / "firmware", "--episodes", "1",
                     "--out", W / "sil-fw-mix")
    ok, msg = one_line_refusal(rc, o, e)
    row("3", "SIL with rp-b's host firmware for rp-a", ok, f"rc={rc} {t:.1f}s: {msg}")


TINY = ["--max-env-steps", "20000", "--n-envs", "64", "--eval-episodes", "20"]


def item4_15():
    name = "rp-twice"
    shutil.rmtree(ROOT / "runs" / name, ignore_errors=True)
    log = W / "twice-a.typescript"
    long = ["--max-env-steps", "150000", "--n-envs", "64", "--eval-episodes", "20"]
    cmd_a = f"{PY} -m training --name {name} --seed 1 {' '.join(long)} --progress"
    # A under a pseudo-tty (the progress bar, item 15); B plain, started while A runs
    a = subprocess.Popen(["script", "-qfec", "stty cols 150 rows 40; " + cmd_a, str(log)], cwd=ROOT, env=ENV,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.5)
    b = subprocess.run([PY, "-m", "training", "--name", name, "--seed", "2", *long,
                        "--no-progress"], cwd=ROOT, env=ENV, capture_output=True, text=True)
    rca = a.wait(timeout=900)
    cfg = json.loads((ROOT / "runs" / name / "config.json").read_text())
    bl = lines(b.stdout, b.stderr)
    el = lines(b.stderr)  # stdout's first line is the "run folder: ..." header, before any check
    row("4", "two trainings with one --name at once", rca in (0, 1) and b.returncode != 0
        and len(el) == 1 and cfg.get("seed") == 1 and "pid" in el[0].lower(),
        f"A rc={rca} (1: target not reached), B rc={b.returncode} stdout+stderr lines={len(bl)} "
        f"(stderr {len(el)}): {bl[-1][:150] if bl else ''}; "
        f"config seed={cfg.get('seed')}")
    text = log.read_bytes().decode(errors="replace")
    frames = [f for f in re.split(r"[\r\n]", text) if f.strip()]
    bar = [f for f in frames if re.search(r"150[,.]?0|150k|/150", f) and "note" not in f]
    last = bar[-1] if bar else (frames[-1] if frames else "")
    eta = any(re.search(r"(eta|<|remaining)\s*\d", f, re.I) or re.search(r"\d+:\d\d", f)
              for f in bar)
    row("15", "progress bar with --max-env-steps 150000", bool(bar) and eta,
        f"{len(bar)} frames naming the budget, ETA={eta}; last: {last.strip()[-150:]!r}")
    m = (ROOT / "runs" / name / "metrics.csv")
    if m.exists():
        tail = m.read_text().splitlines()
        row("15", "  overshoot of the budget reported", True,
            f"metrics.csv last row: {tail[-1][:120]}; see the log's end: "
            f"{' / '.join(x.strip()[-100:] for x in frames[-3:])!r}")


def item5():
    evil = ROOT / "runs" / "train-min-zz;touch PWNED_MAKE;"
    evil.mkdir(parents=True, exist_ok=True)
    for p in (ROOT / "PWNED_MAKE", ROOT / "PWNED"):
        p.unlink(missing_ok=True)
    rc, o, e, _ = sh(["make", "export-c"])
    pwn = (ROOT / "PWNED_MAKE").exists()
    row("5", "mkdir 'runs/train-min-zz;touch PWNED_MAKE;' then make export-c", not pwn,
        f"rc={rc} PWNED_MAKE={pwn}: {lines(o, e)[-1][:120] if lines(o, e) else ''}")
    shutil.rmtree(evil)
    for var in ("RUN", "POLICY_DIR", "SEEDS", "EXPORT_OUT", "FW_BUILD", "SIL_EPISODES"):
        rc, o, e, _ = sh(["make", "-n", "sil" if var != "SEEDS" else "seed-table",
                          f"{var}=runs/x';touch PWNED;'"] + (["RUN=runs/rp-a"] if var != "RUN"
                                                             else []))
        # -n prints the recipes; now really run the non-training ones under a short timeout
        if var != "SEEDS":
            rc, o, e, _ = sh(["make", "export-c" if var in ("RUN", "EXPORT_OUT") else "sil",
                              f"{var}=runs/x';touch PWNED;'"], timeout=120)
        pwn = (ROOT / "PWNED").exists()
        row("5", f"make ... {var}=\"runs/x';touch PWNED;'\"", not pwn, f"rc={rc} PWNED={pwn}")
        (ROOT / "PWNED").unlink(missing_ok=True)
    rc, o, e, _ = py("-m", "training", "--name", "zz;touch PWNED;", *TINY)
    ok, msg = one_line_refusal(rc, o, e)
    row("5", "python -m training --name 'zz;touch PWNED;'", ok and not (ROOT / "runs" /
        "zz;touch PWNED;").exists(), f"rc={rc}: {msg}")


def item6():
    run = built("rp-a", 0)[0]
    for mod, extra in (("training.evaluate", []),
                       ("sim.sil", ["--tiers", "torch", "--out", W / "sil-huge"])):
        rc, o, e, t = py("-m", mod, run, "--episodes", "1000000000", *extra, timeout=300)
        ok, msg = one_line_refusal(rc, o, e)
        row("6", f"{mod} --episodes 1000000000", ok and t < 30, f"rc={rc} {t:.1f}s: {msg}")


def item7():
    cmds = [["-m", "export", "--bogus"], ["-m", "training", "--bogus"],
            ["-m", "training.evaluate", "--bogus"], ["-m", "sim.sil", "--bogus"],
            ["-m", "firmware.gen_link", "--bogus"],
            ["-m", "firmware.gen", "--bogus"], ["-m", "firmware.stamp", "--bogus"],
            ["-m", "export.bench", "--bogus"], ["-m", "training.seed_table", "--bogus"],
            ["-m", "reports", "--bogus"], ["-m", "training", "--n-envs", "abc"],
            ["-m", "export", "runs/rp-a", "--math", "nosuch"], ["-m", "sim.sil"]]
    for c in cmds:
        rc, o, e, _ = py(*c)
        ok, msg = one_line_refusal(rc, o, e)
        row("7", "bad flag: python " + " ".join(c), ok, f"rc={rc} lines={len(lines(o, e))}: {msg}")
    d = W / "genlink-D"
    shutil.rmtree(d, ignore_errors=True)
    rc, o, e, _ = py("-m", "firmware.gen_link", "--system", "nosuch", "--out", d)
    ok, msg = one_line_refusal(rc, o, e)
    row("7", "gen_link --system nosuch --out D", ok and not d.exists(),
        f"rc={rc} D left={d.exists()}: {msg}")
    for mod in ("firmware.gen_legs", "firmware.gen_codec"):
        d2 = W / f"{mod}-D"
        shutil.rmtree(d2, ignore_errors=True)
        rc, o, e, _ = py("-m", mod, "--system", "nosuch", "--out", d2)
        ok, msg = one_line_refusal(rc, o, e)
        row("7", f"{mod} --system nosuch --out D", ok and not d2.exists(),
            f"rc={rc} D left={d2.exists()}: {msg}")
    # torch warnings on refusals: a few refusals that load torch
    run = built("rp-a", 0)[0]
    for c in (["-m", "export", "--torch-module", W / "nosuch.pt", "--out", W / "x1"],
              ["-m", "export", "--sb3-zip", run / "config.json", "--out", W / "x2"],
              ["-m", "export", "--rsl-rl", run / "actor.pt", "--out", W / "x3"],
              ["-m", "export", "--torchscript", run / "actor.pt", "--out", W / "x4"]):
        rc, o, e, _ = py(*c)
        ok, msg = one_line_refusal(rc, o, e)
        row("7", "refusal w/o warnings: python " + " ".join(map(str, c[:3])), ok,
            f"rc={rc} lines={len(lines(o, e))}: {msg}")
    # disk full at a checkpoint (RLIMIT_FSIZE: "File too large"), the file must be named
    name = "rp-fsize"
    shutil.rmtree(ROOT / "runs" / name, ignore_errors=True)
    rc, o, e, _ = sh(f"ulimit -f 40; exec {PY} -m training --name {name} {' '.join(TINY)} "
                     f"--no-progress", shell=True, timeout=600)
    ls = lines(o, e)
    last = ls[-1] if ls else ""
    row("7", "training under ulimit -f 40 (20 KiB files)", rc != 0 and "Traceback" not in e
        and ("runs/" in last or ".pt" in last or ".zip" in last or ".csv" in last),
        f"rc={rc} lines={len(ls)}: {last[:160]}")


def item8():
    fw = built("rp-a", 0)[2] / "host" / "firmware"
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    p = subprocess.Popen([str(fw), "--listen", f"127.0.0.1:{port}"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        idle = socket.create_connection(("127.0.0.1", port), timeout=2)
        time.sleep(0.3)
        stalled, refused, served = 0, 0, 0
        for _ in range(100):
            try:
                c = socket.create_connection(("127.0.0.1", port), timeout=0.5)
                c.settimeout(0.5)
                c.sendall(b"V\r")
                try:
                    data = c.recv(64)
                    if data:
                        served += 1
                    else:
                        refused += 1  # closed at once: refused clearly
                except ConnectionResetError:
                    refused += 1
                except socket.timeout:
                    stalled += 1
                c.close()
            except (socket.timeout, TimeoutError):
                stalled += 1
            except ConnectionRefusedError:
                refused += 1
        idle.close()
        time.sleep(0.3)
        # after the idle client leaves, a new one must be served
        c = socket.create_connection(("127.0.0.1", port), timeout=2)
        c.settimeout(2)
        c.sendall(b"V\r")
        try:
            after = bool(c.recv(64))
        except socket.timeout:
            after = False
        c.close()
        row("8", "idle first client on the host port, 100 later clients",
            stalled == 0 and after, f"stalled={stalled} refused/closed={refused} "
            f"served={served}; served after idle left={after}")
    finally:
        p.terminate()
        p.wait()


def item9():
    tests = subprocess.run(["grep", "-rn", "def test_a_slow_bus_and_an_unread_bus",
                            "tests/firmware/"], cwd=ROOT, capture_output=True, text=True).stdout
    row("9", "legged read-pass race (fixed on another branch)", True,
        "NOT REPLAYED; existing test: " + " ".join(
            f"{ln.split(':')[0]}::{ln.split('def ')[1].split('(')[0]}" for ln in tests.splitlines()))


def item10():
    exp = built("rp-a", 0)[1]
    drv = W / "nan_driver.c"
    drv.write_text(r"""#include <math.h>
#include <stdio.h>
#include "policy.h"
int main(void) {
    static policy_ctx_t ctx; float s[POLICY_STATE_DIM] = {0}; float a[POLICY_OUT_DIM];
    float st = policy_self_test(); policy_init(&ctx); s[1] = NAN;
    int rc = policy_step(&ctx, s, a);
    printf("self_test=%g rc=%d out=%g\n", st, rc, a[0]); return 0; }
""")
    for flags in (["-ffinite-math-only"], ["-funsafe-math-optimizations"], ["-fassociative-math",
                  "-fno-signed-zeros", "-fno-trapping-math"], ["-freciprocal-math"],
                  ["-fno-signed-zeros"], ["-ffast-math"], ["-Ofast"],
                  ["-fno-honor-nans"] if False else ["-ffinite-math-only", "-fno-finite-math-only"]):
        for cc in ("cc", "clang"):
            exe = W / "nan_drv"
            rc, o, e, _ = sh([cc, "-std=c99", "-O2", *flags, f"-I{exp}", str(drv),
                              str(exp / "policy.c"), "-lm", "-o", str(exe)])
            if rc == 0:
                r2, o2, e2, _ = sh([str(exe)])
                res = o2.strip()
                safe = flags == ["-ffinite-math-only", "-fno-finite-math-only"]
                bad = not safe and ("rc=0" in res)
                row("10", f"{cc} {' '.join(flags)}", safe or not bad,
                    f"compiled; {res}" + (" (self-test catches it)" if not bad else ""))
            else:
                row("10", f"{cc} {' '.join(flags)}", "#error" in e or "error" in e,
                    "refused: " + next((ln for ln in e.splitlines() if "error" in ln), "")[:110])
    # CMake: target_compile_options and add_compile_options on the generated target
    for how in ("target_compile_options(policy PRIVATE -ffinite-math-only)",
                "add_compile_options(-ffinite-math-only)",
                "target_compile_options(policy PRIVATE -funsafe-math-optimizations)"):
        proj = W / "cm-flags"
        shutil.rmtree(proj, ignore_errors=True)
        proj.mkdir(parents=True)
        shutil.copy(drv, proj / "main.c")
        pre, post = (how, "") if how.startswith("add_") else ("", how)
        (proj / "CMakeLists.txt").write_text(
            f"cmake_minimum_required(VERSION 3.16)\nproject(app C)\n{pre}\n"
            f"add_subdirectory({exp} policy)\n{post}\nadd_executable(app main.c)\n"
            "target_link_libraries(app policy m)\n")
        rc, o, e, _ = sh(f"cmake -S {proj} -B {proj}/b >/dev/null && cmake --build {proj}/b",
                         shell=True)
        res = ""
        if rc == 0:
            res = sh([str(proj / "b" / "app")])[1].strip()
        row("10", f"cmake {how}", rc != 0 or "rc=0" not in res,
            (f"refused: {next((ln for ln in (o + e).splitlines() if 'rror' in ln), '')[:110]}"
             if rc else f"built; {res}"))


def item11():
    d = W / "rsl"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    code = f"""
import torch, torch.nn as nn
torch.manual_seed(9)
mlp = nn.Sequential(nn.Linear(11, 32), nn.Tanh(), nn.Linear(32, 16), nn.Tanh(), nn.Linear(16, 3))
sd = {{f"actor.{{k}}": v for k, v in mlp.state_dict().items()}}
sd["std"] = torch.ones(3)
torch.save({{"model_state_dict": sd, "iter": 50, "infos": None}}, "{d}/model_50.pt")
"""
    assert py("-c", code)[0] == 0
    rc, o, e, _ = py("-m", "export", "--rsl-rl", d / "model_50.pt", "--out", d / "out",
                     "--no-cost")
    m = json.loads((d / "out" / "export.json").read_text()) if rc == 0 else {}
    said = [ln for ln in lines(o, e) if "activation" in ln]
    row("11", "--rsl-rl tanh actor, no --activation, no saved config", rc == 0 and bool(said)
        and m.get("activation") and "assum" in str(m.get("activation_from")),
        f"rc={rc}; printed: {said[0][:120] if said else 'NOTHING'}; export.json activation="
        f"{m.get('activation')} from={m.get('activation_from')}")
    (d / "params").mkdir()
    (d / "params" / "agent.yaml").write_text("actor:\n  class_name: MLPModel\n  activation: tanh\n")
    rc, o, e, _ = py("-m", "export", "--rsl-rl", d / "model_50.pt", "--out", d / "out2",
                     "--activation", "elu", "--no-cost")
    ok, msg = one_line_refusal(rc, o, e)
    row("11", "--activation elu against params/agent.yaml tanh", ok and not (d / "out2").exists(),
        f"rc={rc}: {msg}")
    rc, o, e, _ = py("-m", "export", "--rsl-rl", d / "model_50.pt", "--out", d / "out3",
                     "--no-cost")
    m = json.loads((d / "out3" / "export.json").read_text()) if rc == 0 else {}
    row("11", "with params/agent.yaml tanh, no flag", m.get("activation") == "tanh",
        f"rc={rc} activation={m.get('activation')} from={m.get('activation_from')}")


def item12():
    # a run export and an sb3 + VecNormalize export and an rsl_rl (normalizer) export
    exp = built("rp-a", 0)[1]
    h = (exp / "policy.h").read_text()
    rd = (exp / "README.md").read_text()
    row("12", "run export: policy.h says what policy_step/act takes", True,
        "policy.h: " + " | ".join(ln.strip()[:90] for ln in h.splitlines()
                                  if re.search(r"scaled|raw|@param (state|in)\b", ln))[:300])
    d = W / "vn"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    code = f"""
import numpy as np, torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
import gymnasium as gym
env = VecNormalize(DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
m = PPO("MlpPolicy", env, n_steps=64, batch_size=64, policy_kwargs=dict(net_arch=[16]))
obs = env.reset()
for _ in range(200): obs, *_ = env.step(np.random.uniform(-2, 2, (1, 1)))
m.save("{d}/model.zip"); env.save("{d}/vecnormalize.pkl")
"""
    rc, o, e, _ = py("-c", code)
    if rc != 0:
        row("12", "sb3 + VecNormalize export", False, "could not make fixture: " + e[-200:])
        return
    rc, o, e, _ = py("-m", "export", "--sb3-zip", d / "model.zip", "--vec-normalize",
                     d / "vecnormalize.pkl", "--out", d / "out", "--no-cost")
    if rc != 0:
        row("12", "sb3 + VecNormalize export", False, f"export rc={rc}: {lines(o, e)[-1:]}")
        return
    h = (d / "out" / "policy.h").read_text()
    rd = (d / "out" / "README.md").read_text()
    claims_scaled = bool(re.search(r"already (scaled|normali[sz]ed)", h))
    hl = [ln.strip() for ln in h.splitlines() if re.search(r"raw|scaled|normali", ln, re.I)]
    rl = [ln.strip() for ln in rd.splitlines() if re.search(r"raw|normali", ln, re.I)]
    row("12", "VecNormalize export: policy.h vs README on the input", not claims_scaled and
        any("raw" in ln for ln in hl), f"policy.h: {' | '.join(hl)[:200]} ;; README: "
        f"{' | '.join(rl)[:160]}")


def item13():
    exp = built("rp-a", 0)[1]
    rd = (exp / "README.md").read_text()
    recipe = "add_subdirectory(path/to/this/folder policy)" in rd
    proj = W / "cm-app"
    shutil.rmtree(proj, ignore_errors=True)
    proj.mkdir(parents=True)
    (proj / "main.c").write_text('#include "policy.h"\nint main(void){return policy_self_test()'
                                 ' < POLICY_SELF_TEST_TOL ? 0 : 1;}\n')
    (proj / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.16)\nproject(app C)\n"
        f"add_subdirectory({exp} policy)\nadd_executable(app main.c)\n"
        "target_link_libraries(app policy)\n")
    rc, o, e, _ = sh(f"cd {proj} && cmake -S . -B build >/dev/null && cmake --build build "
                     f">/dev/null && ./build/app", shell=True)
    row("13", "README add_subdirectory(DIR policy) from a project outside the tree, host",
        recipe and rc == 0, f"recipe in README={recipe} rc={rc} {lines(o, e)[-1:] if rc else ''}")
    # the two-line recipe with the toolchain file: a static library for Cortex-M4F
    (proj / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.16)\nproject(app C)\n"
        f"add_subdirectory({exp} policy)\nadd_library(app STATIC main.c)\n"
        "target_link_libraries(app policy)\n")
    rc, o, e, _ = sh(f"cd {proj} && rm -rf build && cmake -S . -B build -DCMAKE_TOOLCHAIN_FILE="
                     f"{exp}/toolchain-cortex-m4f.cmake >/dev/null && cmake --build build "
                     f">/dev/null && arm-none-eabi-readelf -A build/policy/libpolicy.a | "
                     f"grep -m2 -E 'Tag_CPU_name|Tag_FP_arch'", shell=True)
    row("13", "README toolchain recipe (cortex-m4f), app as a static lib", rc == 0,
        f"rc={rc} {' '.join(lines(o)) or lines(e)[-1:]}")
    (proj / "CMakeLists.txt").write_text(
        "cmake_minimum_required(VERSION 3.16)\nproject(app C)\n"
        f"add_subdirectory({exp} policy)\nadd_executable(app main.c)\n"
        "target_link_libraries(app policy)\n")
    rc, o, e, _ = sh(f"cd {proj} && rm -rf build && cmake -S . -B build -DCMAKE_TOOLCHAIN_FILE="
                     f"{exp}/toolchain-cortex-m4f.cmake >/dev/null && cmake --build build",
                     shell=True)
    row("13", "README toolchain recipe verbatim with add_executable (no startup/ld)", True,
        f"rc={rc} (README says your project brings startup code and linker script) "
        f"{next((ln for ln in (o + e).splitlines() if 'rror' in ln), '')[:100]}")


def item14():
    mods = ["export", "export.bench", "export.peers", "firmware.gen",
            "firmware.gen_codec", "firmware.gen_legs", "firmware.gen_link", "firmware.m4_report",
            "firmware.stamp", "plants.reference_controller", "reports", "reports.quadruped_compare",
            "reports.scale_ablation", "sim.bench", "sim.sil", "training",
            "training.evaluate", "training.iteration_cost", "training.seed_table"]
    times = []
    for m in mods:
        rc, o, e, t = sh(f"time -p {PY} -m {m} --help >/dev/null", shell=True)
        real = float(re.search(r"real (\S+)", e).group(1)) if "real" in e else t
        times.append((real, m, rc))
    times.sort(reverse=True)
    slow = [f"{m} {t:.2f}s" for t, m, rc in times if t >= 1.0]
    bad = [m for t, m, rc in times if rc != 0]
    load = os.getloadavg()[0]
    row("14", f"--help of {len(mods)} commands (load {load:.1f})", not slow and not bad,
        f"slowest: {times[0][1]} {times[0][0]:.2f}s; >=1s: {slow or '-'}; rc!=0: {bad or '-'}; "
        f"all: " + ", ".join(f"{m}={t:.2f}" for t, m, _ in times))
    # make demo: its first line ("run folder: ...") within 10 s; killed right after it
    log = W / "demo.log"
    t0 = time.monotonic()
    with open(log, "w") as f:
        p = subprocess.Popen(["make", "demo"], cwd=ROOT, env=ENV, stdout=f,
                             stderr=subprocess.STDOUT, start_new_session=True)
    while time.monotonic() - t0 < 30 and "run folder:" not in log.read_text():
        time.sleep(0.1)
    dt = time.monotonic() - t0
    os.killpg(p.pid, 15)
    try:
        p.wait(timeout=10)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, 9)
        p.wait()
    first = next((ln for ln in log.read_text().splitlines() if "run folder:" in ln), "")
    folder = first.split()[2] if first else ""
    if folder and (ROOT / folder).is_dir():
        shutil.rmtree(ROOT / folder)
    row("14", "make demo: time to its 'run folder:' line (then killed)", bool(first) and dt < 10,
        f"{dt:.1f}s: {first[:90]}")


# -- own attacks ------------------------------------------------------------------------------
def own():
    run, exp, fw = built("rp-a", 0)
    # A. a truncated export.json
    d = W / "trunc-export"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(exp, d)
    t = (d / "export.json").read_text()
    (d / "export.json").write_text(t[: len(t) // 2])
    rc, o, e, _ = py("-m", "sim.sil", run, "--policy-dir", d, "--tiers", "torch,c", "--episodes",
                     "1", "--out", W / "sil-trunc")
    ok, msg = one_line_refusal(rc, o, e)
    row("A", "truncated export.json -> sil", ok, f"rc={rc}: {msg}")
    rc, o, e, _ = sh(["make", "-s", "firmware", f"POLICY_DIR={d}", "FW_BUILD=/tmp/replay/work/fwb"])
    row("A", "truncated export.json -> make firmware POLICY_DIR=", rc != 0 and
        len(lines(o, e)) <= 3, f"rc={rc} lines={len(lines(o, e))}: {lines(o, e)[-1:]}")
    # B. policy.c a symlink to another export's policy.c (digest recomputed)
    runb, expb, _ = built("rp-b", 1)
    d = W / "symlink-export"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(exp, d)
    (d / "policy.c").unlink()
    (d / "policy.c").symlink_to(expb / "policy.c")
    rc, o, e, _ = py("-m", "sim.sil", run, "--policy-dir", d, "--tiers", "torch,c", "--episodes",
                     "1", "--out", W / "sil-symlink")
    ok, msg = one_line_refusal(rc, o, e)
    row("B", "policy.c symlinked to rp-b's -> sil", ok, f"rc={rc}: {msg}")
    # symlink to an identical file (same bytes): harmless either way
    (d / "policy.c").unlink()
    (d / "policy.c").symlink_to(exp / "policy.c")
    rc, o, e, _ = py("-m", "sim.sil", run, "--policy-dir", d, "--tiers", "torch,c", "--episodes",
                     "1", "--out", W / "sil-symlink2")
    row("B", "policy.c symlinked to identical bytes -> sil", True,
        f"rc={rc} (either is fine): {lines(o, e)[-1:] if rc else 'ran'}")
    # C. run names: unicode, leading dash, dot-dot, long
    for nm in ("pölicy-ü", "-rf", "..", "a/b", "x" * 300, ".hidden"):
        rc, o, e, _ = py("-m", "training", "--name", nm, *TINY, "--no-progress", timeout=20) \
            if nm != ".." else py("-m", "training", f"--name={nm}", *TINY, timeout=20)
        ls = lines(o, e)
        made = (ROOT / "runs" / nm).exists() if len(nm) < 255 and nm not in ("..",) else False
        row("C", f"training --name {nm[:12]!r}", rc != 0 and len(ls) == 1,
            f"rc={rc} lines={len(ls)} made={made}: {ls[-1][:120] if ls else ''}")
    # D. export --out = the export folder itself (re-export), a run folder, the repo root, /tmp
    rc, o, e, _ = py("-m", "export", run, "--out", exp, "--quiet", "--no-cost")
    row("D", "export --out <its own previous export>", rc == 0, f"rc={rc} {lines(o, e)[-1:]}")
    for target in (run, ROOT, ROOT / "runs", Path.home(), W / "userdir"):
        before = sorted(p.name for p in target.iterdir())
        rc, o, e, _ = py("-m", "export", run, "--out", target, "--quiet", "--no-cost")
        after = sorted(p.name for p in target.iterdir())
        ok, msg = one_line_refusal(rc, o, e)
        row("D", f"export --out {target}", ok and before == after,
            f"rc={rc} changed={set(before) ^ set(after) or '-'}: {msg}")
    rc, o, e, _ = py("-m", "sim.sil", run, "--tiers", "torch", "--episodes", "1", "--out", exp)
    ok, msg = one_line_refusal(rc, o, e)
    row("D", "sil --out <the export folder>", ok and (exp / "policy.c").exists(),
        f"rc={rc}: {msg}")
    sil_out = W / "sil-fresh"  # a SIL output (item 2 made it): an export must not replace it
    rc, o, e, _ = py("-m", "export", run, "--out", sil_out, "--quiet", "--no-cost")
    ok, msg = one_line_refusal(rc, o, e)
    row("D", "export --out <a SIL output>", ok and (sil_out / "summary.json").exists(),
        f"rc={rc}: {msg}")
    rc, o, e, _ = py("-m", "sim.sil", run, "--tiers", "torch", "--episodes", "1", "--out", ROOT)
    ok, msg = one_line_refusal(rc, o, e)
    row("D", "sil --out <repo root>", ok and (ROOT / "Makefile").exists(), f"rc={rc}: {msg}")
    # E. a firmware stamp edited by hand to claim rp-b's export is rp-a's
    stamp = fw / "host" / "firmware.export.json"
    fwb = ROOT / "build" / "firmware" / "rp-b" / "host"
    d = W / "stamp"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    shutil.copy(fwb / "firmware", d / "firmware")
    shutil.copy(stamp, d / "firmware.export.json")  # rp-a's stamp beside rp-b's binary
    rc, o, e, _ = py("-m", "sim.sil", run, "--policy-dir", exp, "--tiers", "torch,c,firmware",
                     "--firmware", d / "firmware", "--episodes", "2", "--out", W / "sil-stamp")
    row("E", "rp-b's host firmware with rp-a's stamp copied beside it -> sil", rc != 0,
        f"rc={rc}: {(lines(o, e) or [''])[-1][:160]}")
    # F. actor.pt: a valid zip with an extra member, and one with a duplicated data member name
    src = fresh_run("rp-extra-src")
    dst = ROOT / "runs" / "rp-extra"
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    with zipfile.ZipFile(dst / "actor.pt", "a") as z:
        prefix = z.namelist()[0].split("/")[0]
        z.writestr(f"{prefix}/data/99", b"\0" * 64)
    rc, o, e, _ = py("-m", "export", dst, "--out", W / "extra-export", "--quiet", "--no-cost")
    same = rc == 0 and [ln for ln in (W / "extra-export" / "policy.c").read_text().splitlines()
                        if not re.search(r"rp-extra|sha256|[0-9a-f]{16}", ln)] == \
        [ln for ln in (exp / "policy.c").read_text().splitlines()
         if not re.search(r"rp-a|sha256|[0-9a-f]{16}", ln)]
    row("F", "actor.pt + an extra data/99 member -> export", rc != 0 or same,
        f"rc={rc} " + ("accepted, weights identical to the clean export's" if same else
                       str(lines(o, e)[-1:])))
    shutil.rmtree(dst)
    shutil.copytree(src, dst)
    import io
    import warnings
    zin = zipfile.ZipFile(src / "actor.pt")
    names = zin.namelist()
    data0 = next(n for n in names if n.endswith("/data/0"))
    for order in ("fake first", "fake last"):
        buf = io.BytesIO()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with zipfile.ZipFile(buf, "w") as z:
                for n in names:
                    if n == data0 and order == "fake first":
                        z.writestr(n, b"\x01" * len(zin.read(n)))
                    z.writestr(n, zin.read(n))
                    if n == data0 and order == "fake last":
                        z.writestr(n, b"\x01" * len(zin.read(n)))
        (dst / "actor.pt").write_bytes(buf.getvalue())
        out = W / "dup-export"
        shutil.rmtree(out, ignore_errors=True)
        rc, o, e, _ = py("-m", "export", dst, "--out", out, "--quiet", "--no-cost")
        ok, msg = one_line_refusal(rc, o, e)
        if rc == 0:
            keep = lambda t, k: [ln for ln in t.splitlines()
                                 if not re.search(k + r"|sha256|[0-9a-f]{16}", ln)]
            ok = keep((out / "policy.c").read_text(), "rp-extra") == \
                keep((exp / "policy.c").read_text(), "rp-a")
            msg = f"accepted; weights identical to the clean export's: {ok}"
        row("F", f"actor.pt with two data/0 members ({order}, other bytes) -> export", ok,
            f"rc={rc}: {msg}")

    # G. make report-quick into an export (PY=true: only its shell lines run)
    d = W / "exp-copy"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(exp, d)
    (d / "NOTES.txt").write_text("mine")
    rc, o, e, _ = sh(["make", "report-quick", f"REPORT_QUICK_DIR={d}", "PY=true"])
    row("G", "make report-quick REPORT_QUICK_DIR=<an export with the user's NOTES.txt>",
        rc != 0 and (d / "NOTES.txt").exists() and (d / "export.json").exists(),
        f"rc={rc} kept={(d / 'NOTES.txt').exists()}: {(lines(e) or [''])[0][:120]}")


ITEMS = {"1": item1, "2": item2, "3": item3, "4": item4_15, "5": item5, "6": item6, "7": item7,
         "8": item8, "9": item9, "10": item10, "11": item11, "12": item12, "13": item13,
         "14": item14, "own": own}

if __name__ == "__main__":
    W.mkdir(parents=True, exist_ok=True)
    for k in (sys.argv[1:] or list(ITEMS)):
        try:
            ITEMS[k]()
        except Exception as exc:  # the replay itself broke: say so, go on
            row(k, "replay script error", False, f"{type(exc).__name__}: {exc}"[:200])
    print("\nSUMMARY")
    for it, what, res in ROWS:
        print(f"{it:5} | {what} | {res}")
    print(f"{sum(r[2].startswith('FAIL') for r in ROWS)} FAIL of {len(ROWS)}")
