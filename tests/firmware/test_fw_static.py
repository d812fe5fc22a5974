"""Static checks of the firmware: warnings are errors on gcc, clang and arm-none-eabi-gcc; the
Cortex-M4F ELF links no heap function and its worst-case stack fits the reserved stack."""
from __future__ import annotations

import json
import shutil

import pytest

from tests.firmware.conftest import STUB_POLICY, make


@pytest.mark.slow
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_host_builds_warning_free(fw_build, cc):
    """The host firmware and the test shim build with -Wall -Wextra -Wpedantic -Werror on gcc and clang."""
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    out = fw_build / cc
    make("firmware", "fw-shim", CC=cc, POLICY_DIR=str(STUB_POLICY), FW_BUILD=str(out))
    assert (out / "stub_policy/host/firmware").is_file()


@pytest.fixture(scope="module")
def m4_report(fw_build):
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (Debian: gcc-arm-none-eabi)")
    make("firmware-m4", POLICY_DIR=str(STUB_POLICY), FW_BUILD=str(fw_build / "m4"))
    return json.loads((fw_build / "m4/stub_policy/m4/report.json").read_text())


@pytest.mark.slow
def test_m4_has_no_heap_and_bounded_stack(m4_report):
    """The Cortex-M4F ELF (built -Werror) has no malloc/free/calloc/realloc/_sbrk, and its
    worst-case stack from -fstack-usage, exception frame included, fits the 4 KiB reserved."""
    assert m4_report["heap_symbols"] == []
    assert 0 < m4_report["stack_worst_bytes"] <= m4_report["stack_limit_bytes"] == 4096
    assert m4_report["stack_worst_path"][:2] == ["Reset_Handler", "main"]
    assert 0 < m4_report["flash_bytes"] < 64 * 1024
