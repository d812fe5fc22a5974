"""python -m export: export a run or a foreign actor to C99 + Eigen with its cost report.

    python -m export runs/<name> [--out DIR]
    python -m export --torch-module FILE --out DIR        (a torch.save'd nn.Sequential)
    python -m export --torchscript FILE --out DIR         (a torch.jit.save'd MLP)
    python -m export --sb3-zip FILE [--vec-normalize PKL] --out DIR
                                                          (an SB3 PPO/A2C/SAC/TD3 MlpPolicy zip)
    python -m export --rsl-rl FILE --out DIR              (an rsl_rl 1.x-5.x checkpoint)

A foreign actor is exported as a bare network (``policy_infer`` and the self-test); with
``--system cartpole --augmentation-group both`` the full policy (``policy_step``) is generated
too. Errors are one line on stderr and exit status 2; no partial output is left behind.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from export import cgen
from export.network import ExportError

DEFAULT_ROOT = Path("build/export")


def parse(argv: list[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m export", description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group()
    ap.add_argument("run", nargs="?", type=Path, help="run directory (runs/<name>)")
    src.add_argument("--torch-module", type=Path, help="torch.save(nn.Sequential) file")
    src.add_argument("--torchscript", type=Path, help="TorchScript module (torch.jit.save)")
    src.add_argument("--sb3-zip", type=Path, help="stable-baselines3 PPO/A2C/SAC/TD3 .zip")
    src.add_argument("--rsl-rl", type=Path,
                     help="rsl_rl checkpoint (1.x-5.x), actor state dict or its TorchScript export")
    ap.add_argument("--vec-normalize", type=Path,
                    help="with --sb3-zip: the VecNormalize.save file of the training run "
                         "(observation statistics folded into the C)")
    ap.add_argument("--out", type=Path, help="output directory (default build/export/<name>)")
    ap.add_argument("--prefix", default="policy", help="C identifier prefix (default policy)")
    ap.add_argument("--math", choices=("fast", "libm"), default="fast",
                    help="fast: the project's sin/cos/expm1 approximations, no libm (default); "
                         "libm: <math.h>")
    ap.add_argument("--system", help="system of a foreign actor, to generate the full policy")
    ap.add_argument("--augmentation-group", help="augmentation group of a foreign actor")
    ap.add_argument("--activation", choices=("elu", "relu", "tanh"),
                    help="hidden activation of an --sb3-zip / --rsl-rl actor when the file does "
                         "not say (rsl_rl default elu, SB3 default tanh)")
    ap.add_argument("--no-cost", action="store_true", help="skip the ARM builds and emulation")
    ap.add_argument("--quiet", action="store_true", help="do not print the report table")
    args = ap.parse_args(argv)
    foreign = [a for a in (args.torch_module, args.torchscript, args.sb3_zip, args.rsl_rl)
               if a is not None]
    if (args.run is None) == (not foreign):
        ap.error("give exactly one of RUN_DIR, --torch-module, --torchscript, --sb3-zip, --rsl-rl")
    if foreign and args.out is None:
        ap.error("--out is required for --torch-module / --torchscript / --sb3-zip / --rsl-rl")
    if args.vec_normalize is not None and args.sb3_zip is None:
        ap.error("--vec-normalize goes with --sb3-zip")
    return args


def load(args):
    from export import sources

    if args.run is not None:
        return sources.load_run(args.run)
    if args.torch_module is not None:
        return sources.load_torch_module(args.torch_module)
    if args.torchscript is not None:
        return sources.load_torchscript(args.torchscript)
    if args.sb3_zip is not None:
        return sources.load_sb3_zip(args.sb3_zip, activation=args.activation,
                                    vec_normalize=args.vec_normalize)
    return sources.load_rsl_rl(args.rsl_rl, activation=args.activation or "elu")


def main(argv: list[str] | None = None) -> int:
    args = parse(sys.argv[1:] if argv is None else argv)
    try:
        from export.pipeline import export

        source = load(args)
        if (args.system is None) != (args.augmentation_group is None) and args.run is None:
            raise ExportError("--system and --augmentation-group go together")
        out = args.out or DEFAULT_ROOT / source.name
        result = export(source, out, cgen.Options(prefix=args.prefix, math=args.math),
                        system=args.system, augmentation_group=args.augmentation_group,
                        cost=not args.no_cost)
    except ExportError as exc:
        print(f"export: error: {exc}", file=sys.stderr)
        return 2
    if not args.quiet:
        report = result.out_dir / "report.md"
        if report.is_file():
            print(report.read_text(), end="")
        manifest = json.loads((result.out_dir / "export.json").read_text())
        print(f"exported {manifest['name']} -> {result.out_dir}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
