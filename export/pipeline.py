"""One export: Source -> generated files in a fresh directory, renamed into place at the end.

Nothing is left behind on failure: the files are written into a temporary directory beside
the destination, and only a complete export replaces the destination (``os.replace``).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from export import __version__, cgen, dropin, eigen
from export.deployable import DeployablePolicy
from export.network import ExportError, Network
from export.sources import Source
from plants.system import System

N_VECTORS = 4
"""embedded self-test vectors per kind (kept small: they cost flash)"""


def get_system(name: str) -> System:
    from plants.systems import get_system as lookup

    try:
        return lookup(name)
    except (KeyError, ValueError) as exc:
        raise ExportError(f"unknown system {name!r} ({exc})") from None


@dataclass(frozen=True)
class Exported:
    """What one export produced (files are already in ``out_dir``)."""

    out_dir: Path
    source: Source
    full: cgen.FullPolicy | None
    options: cgen.Options
    math_calls: dict[str, int]


def input_ranges(system: System) -> tuple[np.ndarray, np.ndarray]:
    """Declared input ranges for seeded random test inputs: each scaled observation within
    +-3 (a generous multiple of what training sees), prev action in [-1, 1].
    For the cartpole: |x| <= 9.1 m, |theta| <= 9.4 rad, |x_dot| <= 13 m/s, |theta_dot| <= 46 rad/s."""
    half = 3.0 / np.asarray(system.obs_scales[: system.n_state], dtype=np.float64)
    return -half, half


def edge_states(system) -> np.ndarray:
    """Zeros, range limits, angles on the wrap boundaries, huge and non-finite values."""
    lo, hi = input_ranges(system)
    pi = np.float32(np.pi)
    rows = [np.zeros(4), lo, hi, [0, pi, 0, 0], [0, -pi, 0, 0], [0, 2 * pi, 0, 0],
            [0, 3 * pi, 0, 0], [0, -3 * pi, 0, 0], [0, 1e4, 0, 0], [0, -1e30, 0, 0],
            [1e30, 0, 0, 0], [0, 0, 1e30, 0], [0, 0, 0, 1e6], [0, 0, 0, -1e6], [0, 0, 0, 1e13],
            [3.4e38, 3.4e38, 3.4e38, 3.4e38], [np.nan, 0, 0, 0], [0, np.inf, 0, 0],
            [0, 0, -np.inf, 0], [0, 0, 0, np.nan], [1e-40, -1e-40, 1e-45, 0]]
    return np.array(rows, dtype=np.float32)


def make_vectors(network: Network, full: cgen.FullPolicy | None, seed: int = 0) -> cgen.Vectors:
    """Seeded inputs; expected outputs from the torch reference in double precision."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.0, 2.0, (N_VECTORS, network.n_in)).astype(np.float32)
    mlp64 = network.to_torch().double()
    with torch.no_grad():
        y = mlp64(torch.from_numpy(x).double()).numpy().astype(np.float32)
    if full is None:
        return cgen.Vectors(x, y)
    lo, hi = input_ranges(full.system)
    state = rng.uniform(lo / 3, hi / 3, (N_VECTORS, full.system.n_state)).astype(np.float32)
    state[0] = 0.0  # at rest, upright
    prev = rng.uniform(-1, 1, (N_VECTORS, full.system.n_action)).astype(np.float32)
    pol = DeployablePolicy(full.system, full.augmentation_group, network.to_torch()).double()
    with torch.no_grad():
        _, command = pol(torch.from_numpy(state).double(), torch.from_numpy(prev).double())
    return cgen.Vectors(x, y, state, prev, command.numpy().astype(np.float32))


def render(source: Source, full: cgen.FullPolicy | None, options: cgen.Options
           ) -> tuple[dict[str, str], dict[str, int]]:
    """All generated text files by name, and the augmentation's math calls per step."""
    net = source.network
    if full is not None and net.n_in != full.n_in:
        raise ExportError(f"{source.checkpoint}: the network takes {net.n_in} inputs but the "
                          f"{full.system.name} observation with augmentation group "
                          f"{full.augmentation_group!r} has {full.n_in}")
    banner = cgen.Banner(source.name, source.checkpoint.name, source.checkpoint_sha256,
                         tuple(sorted(source.extra_files.items())))
    vec = make_vectors(net, full)
    p = options.prefix
    c_text, calls = cgen.source(net, full, vec, banner, options)
    files = {f"{p}.h": cgen.header(net, full, banner, options), f"{p}.c": c_text,
             f"{p}_vectors.h": cgen.vectors_header(vec, full, banner, options),
             f"{p}_eigen.hpp": eigen.header(net, full, vec, banner, options),
             "CMakeLists.txt": dropin.cmake_lists(p, cgen._uses_libm(c_text, options.math), banner),
             "README.md": dropin.readme(net, full, options, banner)}
    return files, calls


def full_policy(source: Source, system: str | None, group: str | None
                ) -> cgen.FullPolicy | None:
    system = system or source.system
    group = group or source.augmentation_group
    if system is None:
        return None
    sysdef = get_system(system)
    if group not in sysdef.augmentation_groups:
        raise ExportError(f"unknown augmentation group {group!r} for {system}; choose one of "
                          f"{sorted(sysdef.augmentation_groups)}")
    return cgen.FullPolicy(sysdef, group)


def size_guard(source: Source, cost: bool) -> None:
    """Refuse (with the cost report) or warn (without it) before any work when the weights
    alone do not fit a target part's flash: the cost builds would fail to link after minutes
    of rendering and compiling, and the C would not fit the part."""
    import sys

    from export.target import TARGETS

    net = source.network
    need = 4 * (net.n_params + net.n_stage_params)
    over = [f"{t.name} ({t.part}: {t.flash_bytes:,} B)" for t in TARGETS.values()
            if need > t.flash_bytes]
    if not over:
        return
    msg = (f"{source.checkpoint}: the weights alone need {need:,} B of flash "
           f"({net.n_params:,} float32 parameters), more than {', '.join(over)}")
    if cost:
        raise ExportError(msg + "; export with --no-cost for a larger part")
    print(f"export: warning: {msg}", file=sys.stderr)


def export(source: Source, out_dir: Path, options: cgen.Options = cgen.Options(),
           system: str | None = None, augmentation_group: str | None = None,
           cost: bool = True) -> Exported:
    """Generate everything for ``source`` into ``out_dir`` (replaced only when complete)."""
    from export import report

    if not options.prefix.isidentifier() or not options.prefix.islower():
        raise ExportError(f"prefix {options.prefix!r} must be a lower-case C identifier")
    full = full_policy(source, system, augmentation_group)
    size_guard(source, cost)
    files, calls = render(source, full, options)
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        for name, text in files.items():
            (tmp / name).write_text(text)
        manifest = {"generator": f"tinypolicy export {__version__}", "name": source.name,
                    "prefix": options.prefix, "math": options.math, "kind": source.kind,
                    "full_policy": full is not None,
                    "system": full.system.name if full else None,
                    "augmentation_group": full.augmentation_group if full else None,
                    "sizes": source.network.sizes,
                    "input_stage": getattr(source.network.input_stage, "what", None),
                    "output_stage": getattr(source.network.output_stage, "what", None),
                    "checkpoint": source.checkpoint.name,
                    "checkpoint_sha256": source.checkpoint_sha256}
        (tmp / "export.json").write_text(json.dumps(manifest, indent=2) + "\n")
        result = Exported(tmp, source, full, options, calls)
        if cost:
            report.write(result)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Exported(out_dir, source, full, options, calls)
