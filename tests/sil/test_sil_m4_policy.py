"""The Cortex-M4F firmware built on the run's exported policy (not the stand-in): warnings as
errors, no heap symbols, worst-case stack within the reserved stack."""
from __future__ import annotations

import json
import shutil

import pytest

from tests.firmware.conftest import make


def test_m4_with_exported_policy(sil_export, tmp_path):
    """firmware-m4 on the export links without malloc/free/calloc/realloc and its -fstack-usage
    worst case (exception frame included) fits 4 KiB."""
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    make("firmware-m4", POLICY_DIR=str(sil_export), FW_BUILD=str(tmp_path))
    report = json.loads((tmp_path / sil_export.name / "m4/report.json").read_text())
    assert report["heap_symbols"] == []
    assert report["stack_worst_bytes"] <= report["stack_limit_bytes"]
    assert report["flash_bytes"] < 64 * 1024
