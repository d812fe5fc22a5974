"""Generate any system's CAN link from the link it declares (``System.link``, ``plants.link``):
the DBC, its cantools C codec and the link table header that the firmware core reads (sizes,
per-signal decode table, outputs, the control period and the watchdog).

    python -m firmware.gen_link --system cartpole --out build/link/cartpole
    python -m firmware.gen_link --policy-dir build/export/<run> --out DIR   (the export's system)

A link with an actuator protocol (``firmware.link_actuators``: one bus per leg, node frames)
writes DIR/tplegs.dbc, DIR/tplegs.{h,c} and DIR/tplegs_link.h; the policy-action link
(``firmware.link_policy``) DIR/tinypolicy.dbc, DIR/tpcan.{h,c} and DIR/tplink.h. The other
kind's files are removed from DIR, so a build sees one. The cartpole's output is committed
(firmware/tinypolicy.dbc, firmware/link_cartpole/) and a test diffs it against a fresh one, so its
link stays bit for bit what it was.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path

from common import cli

DBC_NAME = "tinypolicy.dbc"
"""the policy-action link's DBC (``firmware.link_policy.DBC_NAME``)"""


def link_text(system_name: str):
    """``system_name``'s link renderer: a ``LegLink`` or a ``PolicyLink`` (both: ``dbc_text``,
    ``config_header``, and their files' names as class attributes)."""
    from firmware import link_actuators, link_policy
    from plants.link import link_of

    system, link = link_of(system_name)
    if link.actuator_protocol is not None:
        return link_actuators.leg_link(system_name)
    return link_policy.PolicyLink(system, link)


def dbc_text(system_name: str) -> str:
    """The DBC of ``system_name``'s link."""
    return link_text(system_name).dbc_text()


def config_header(system_name: str) -> str:
    """The link table header of ``system_name``'s link."""
    return link_text(system_name).config_header()


def system_of_export(policy_dir: Path) -> str:
    """The system an export names, once its files match export.json's digests (the first
    step of every firmware build); a hand-written policy folder's export.json is taken as is."""
    from export.manifest import is_ours, verify

    try:
        manifest = json.loads((policy_dir / "export.json").read_text())
        system = manifest["system"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{policy_dir}: no export.json naming its system ({exc})") from None
    if is_ours(manifest):
        verify(policy_dir)
    if not isinstance(system, str):
        raise ValueError(f"{policy_dir}: a bare-network export (no system); the firmware needs a "
                         "full-policy export (python -m export RUN)")
    return system


def _write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def generate(system_name: str, out_dir: Path) -> list[Path]:
    """Write the DBC, the cantools C codec and the link table of ``system_name`` into
    ``out_dir``, and remove the other kind of link's files from it."""
    from firmware import gen_codec, link_actuators, link_policy

    # both texts first: a bad system is refused before the folder exists
    renderer = link_text(system_name)
    text, header_text = renderer.dbc_text(), renderer.config_header()
    out_dir.mkdir(parents=True, exist_ok=True)
    for kind in (link_policy, link_actuators):
        if kind.DBC_NAME != renderer.DBC_NAME:
            for name in kind.FILES:
                (out_dir / name).unlink(missing_ok=True)
    dbc = out_dir / renderer.DBC_NAME
    _write(dbc, text)
    written = [dbc]
    with tempfile.TemporaryDirectory() as tmp:
        for path in gen_codec.generate(Path(tmp), dbc, renderer.DATABASE_NAME):
            _write(out_dir / path.name, path.read_text())
            written.append(out_dir / path.name)
    header = out_dir / renderer.HEADER_NAME
    _write(header, header_text)
    return [*written, header]


def run_cli(prog: str, doc: str, generate_fn, argv: list[str] | None = None,
            policy_dir: bool = True) -> int:
    """The generator's command line: ``--system`` (or ``--policy-dir``, an export naming its
    system) and ``--out``; prints the files written, a bad system or export is one line, rc 2."""
    parser = cli.ArgumentParser(prog=prog, description=doc.splitlines()[0])
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument("--system", help="a system name or dotted module path")
    if policy_dir:
        which.add_argument("--policy-dir", type=Path,
                           help="an export: its export.json names the system")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    args = parser.parse_args(argv)
    try:
        system = args.system or system_of_export(args.policy_dir)
        for path in generate_fn(system, args.out):
            print(path)
    except ValueError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return 2
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli("gen_link", __doc__, generate, argv)


if __name__ == "__main__":
    sys.exit(main())
