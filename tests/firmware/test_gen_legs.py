"""The legged message set (firmware/gen_legs.py): generated from the quadruped's definition, the
ids and buses the README states, every measured entry carried exactly once (by a motor reply or
a node frame); python -m firmware.gen picks the kind and leaves one kind's files; bad input is
one line, rc 2."""
from __future__ import annotations

import subprocess
import sys

import cantools
import numpy as np

from firmware.gen_legs import LegLink, is_legged
from plants.systems import get_system
from tests.firmware.conftest import ROOT


def test_the_quadruped_bus_layout():
    link = LegLink("quadruped")
    db = cantools.database.load_string(link.dbc_text(), database_format="dbc")
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {"SIM_COMMAND": 0x10, "IMU_0": 0x100, "IMU_1": 0x101, "IMU_2": 0x102,
                   "EST_0": 0x103, "EST_1": 0x104, "EST_2": 0x105, "EST_3": 0x106,
                   "OPERATOR_0": 0x107, "SIM_STEP": 0x108, "FW_STATUS": 0x180}
    assert link.legs == ("FR", "FL", "HR", "HL") and link.per_bus == 3
    assert link.addresses[:4] == [("FR", 1), ("FR", 2), ("FR", 3), ("FL", 1)]
    carried = [i for m in link.motor_state for i in m] + [s.state for s in link.signals]
    assert sorted(carried) == list(range(link.system.n_state))  # each entry exactly once
    nodes = {s.name: s.node for s in link.signals}
    assert nodes["g_z"] == nodes["w_x"] == "IMU" and nodes["z"] == nodes["contact_HL"] == "EST"
    assert nodes["z_cmd"] == "OPERATOR"


def test_node_frames_decode_to_the_quantised_state():
    link = LegLink("quadruped")
    state = np.linspace(-0.9, 0.9, link.system.n_state)
    want = link.quantize_body(state)
    got = np.array(state)
    for msg in link.node_frames(7, state):
        sig = link.codec.decode(msg).signals
        assert sig["SEQ8"] == 7
        for s in link.signals:
            if s.name.upper() in sig:
                got[s.state] = sig[s.name.upper()]
    assert np.array_equal(got.astype(np.float32), want.astype(np.float32))


def test_gen_picks_the_kind_and_keeps_one(tmp_path):
    def gen(system):
        return subprocess.run([sys.executable, "-m", "firmware.gen", "--system", system, "--out",
                               str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=300)

    assert gen("cartpole").returncode == 0
    assert (tmp_path / "tplink.h").read_bytes() == (ROOT / "firmware/link_cartpole/tplink.h").read_bytes()
    assert gen("quadruped").returncode == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["tplegs.c", "tplegs.dbc", "tplegs.h", "tplegs_link.h"]
    assert is_legged(get_system("quadruped")) and not is_legged(get_system("cartpole"))
    bad = subprocess.run([sys.executable, "-m", "firmware.gen_legs", "--system", "cartpole",
                          "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "not a legged" in bad.stderr
