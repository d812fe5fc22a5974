"""The link generator: the cartpole's committed link (firmware/tinypolicy.dbc, firmware/link_cartpole) is
exactly what python -m firmware.gen_link renders from its system definition, so those files are
golden outputs; another system gets its own frames; bad input is one line, rc 2."""
from __future__ import annotations

import json
import subprocess
import sys

import can
import cantools
import numpy as np
import pytest

from firmware.codec import Codec
from firmware.gen_link import dbc_text
from tests.firmware.conftest import ROOT

GOLDEN = {"tinypolicy.dbc": ROOT / "firmware/tinypolicy.dbc",
          "tpcan.h": ROOT / "firmware/link_cartpole/tpcan.h", "tpcan.c": ROOT / "firmware/link_cartpole/tpcan.c",
          "tplink.h": ROOT / "firmware/link_cartpole/tplink.h"}


def gen_link(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "firmware.gen_link", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


def test_cartpole_link_is_the_committed_one_byte_for_byte(tmp_path):
    proc = gen_link("--system", "cartpole", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    for name, golden in GOLDEN.items():
        assert (tmp_path / name).read_bytes() == golden.read_bytes(), \
            f"{name} differs from {golden}: run python -m firmware.gen_link --system cartpole"


def test_the_system_codec_of_the_cartpole_is_the_committed_codec():
    fixed, generated = Codec(), Codec.for_system("cartpole")
    state = np.array([0.25, -3.0, 1.5e-3, -42.0])
    assert [m.data for m in fixed.state_frames(9, state)] == \
        [m.data for m in generated.state_frames(9, state)]
    assert generated.action_signals == (("FW_ACTION", "FORCE"),)


def test_a_system_without_link_gets_frames_from_its_state(tmp_path):
    name = "tests.plants.pendulum"
    db = cantools.database.load_string(dbc_text(name), database_format="dbc")
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {"SIM_COMMAND": 0x10, "SIM_STATE_0": 0x100, "SIM_STEP": 0x101,
                   "FW_ACTION": 0x180, "FW_STATUS": 0x181}
    action = db.get_message_by_name("FW_ACTION").get_signal_by_name("ACTION_0")
    assert (action.minimum, action.maximum, action.is_float) == (-2, 2, True)
    codec = Codec.for_system(name)
    (frame,) = codec.state_frames(3, np.array([0.5, -7.25]))
    decoded = db.decode_message(frame.arbitration_id, frame.data)
    assert (decoded["THETA"], decoded["THETA_DOT"], decoded["SEQ8"]) == (0.5, -7.25, 3)
    assert codec.decode(can.Message(arbitration_id=0x100, data=frame.data,
                                    is_extended_id=False)).signals["THETA_DOT"] == -7.25


@pytest.mark.parametrize("args, needle", [
    (["--system", "nosuchplant"], "unknown system"),
    (["--policy-dir", "{bare}"], "bare-network export"),
    (["--policy-dir", "{missing}"], "no export.json"),
])
def test_bad_input_is_one_line(tmp_path, args, needle):
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "export.json").write_text(json.dumps({"system": None}))
    args = [a.format(bare=bare, missing=tmp_path / "missing") for a in args]
    proc = gen_link(*args, "--out", str(tmp_path / "out"))
    assert proc.returncode == 2 and needle in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()  # issue 20 item 7: a refusal leaves no folder
