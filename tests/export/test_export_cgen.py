"""Generated C: golden copy, determinism, bit-exact weights, clean builds on every compiler."""
from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from export import cgen, fastmath
from export.network import make_network
from export.pipeline import full_policy, render
from export.sources import Source
from export.measure.target import WARNINGS

GOLDEN = Path(__file__).with_name("golden")
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
M0P = ["-mcpu=cortex-m0plus", "-mthumb", "-mfloat-abi=soft"]


def tiny_source(sizes=(10, 3, 1), act="elu", seed=0) -> Source:
    rng = np.random.default_rng(seed)
    layers = [(rng.normal(0, 0.7, (o, i)), rng.normal(0, 0.3, o),
               act if k < len(sizes) - 2 else "none")
              for k, (i, o) in enumerate(zip(sizes[:-1], sizes[1:]))]
    net = make_network(layers, "tiny")
    return Source("tiny", net, Path("tiny.pt"), "0" * 64, 1234, 567, kind="torch-module")


def render_tiny(**kw):
    src = tiny_source()
    full = full_policy(src, "cartpole", "both")
    return render(src, full, cgen.Options(**kw))[0]


def test_golden_tiny_cartpole_policy():
    """A 10-3-1 ELU cartpole policy renders byte for byte as the committed golden files, the
    model files and the shared runtime (regenerate with UPDATE_GOLDEN=1 after an intended
    change, and review the diff). A changed runtime must carry a new TP_RUNTIME_VERSION."""
    files = render_tiny()
    runtime, golden_runtime = files[fastmath.RUNTIME_NAME], GOLDEN / fastmath.RUNTIME_NAME
    if golden_runtime.is_file() and golden_runtime.read_text() != runtime:
        assert fastmath.runtime_version(runtime) != fastmath.runtime_version(
            golden_runtime.read_text()), "the runtime changed: bump TP_RUNTIME_VERSION"
    if os.environ.get("UPDATE_GOLDEN"):
        GOLDEN.mkdir(exist_ok=True)
        for name, text in files.items():
            (GOLDEN / name).write_text(text)
    for name, text in files.items():
        assert (GOLDEN / name).read_text() == text, f"{name} differs from tests/export/golden"


def test_exports_differ_only_in_model_files():
    """Exports of different networks, systems, math modes and prefixes all carry the same
    runtime (the committed export/runtime/ header, byte for byte); each model file includes it
    and checks its version."""
    version = fastmath.runtime_version()
    for name, files in _variants():
        assert files[fastmath.RUNTIME_NAME] == fastmath.runtime_text(), name
        c_file = next(f for f in files if f.endswith(".c"))
        assert f'#include "{fastmath.RUNTIME_NAME}"' in files[c_file], name
        assert f"#if TP_RUNTIME_VERSION != {version}\n#error" in files[c_file], name
    model = {n for n in render_tiny() if n != fastmath.RUNTIME_NAME}
    assert model == {"policy.h", "policy.c", "policy_vectors.h", "policy_eigen.hpp",
                     "CMakeLists.txt", "README.md"}  # the last two: the drop-in library's


def test_generation_is_deterministic():
    """Two renders of the same input are identical (no dates, no dict-order effects)."""
    assert render_tiny() == render_tiny()


def _c_array(text: str, name: str) -> np.ndarray:
    body = re.search(rf"{name}\[[^=]*= \{{(.*?)\n\}};", text, re.S).group(1)
    vals = [float.fromhex(v.rstrip("f")) for v in re.findall(r"-?0x[0-9a-fp.+-]+f", body)]
    return np.float32(vals)


def _bits(a) -> np.ndarray:
    return np.asarray(a, np.float32).ravel().view(np.uint32)


def _unpack_long(flat: np.ndarray, n_in: int, n_out: int, n_fused: int):
    """(bias, weight, fused weight.T) read back from a long-row layer's flat array, walking it
    in the order the generated loop reads it: per group, biases, then inputs k-major."""
    bias, w, v = np.zeros(n_out, np.float32), np.zeros((n_out, n_in), np.float32), \
        np.zeros((n_out, n_fused), np.float32)
    pos, j0 = 0, 0
    for units in cgen.group_sizes(n_out):
        bias[j0:j0 + units] = flat[pos:pos + units]
        pos += units
        for k in range(n_in):  # k-major inside each step of inputs: the same as k-major overall
            w[j0:j0 + units, k] = flat[pos:pos + units]
            pos += units
        v[j0:j0 + units] = flat[pos:pos + units * n_fused].reshape(units, n_fused)
        pos += units * n_fused
        j0 += units
    assert pos == len(flat)
    return bias, w, v


@pytest.mark.parametrize("sizes", [(10, 14, 1), (6, 20, 8, 2), (20, 5, 7), (10, 33, 2),
                                   (37, 12, 9)])
def test_weights_written_bit_exact(sizes):
    """Every weight and bias parses back from the C hex floats to the same float32 bits, in the
    packed layout: row j of l<i> = bias, weight[j][:], then (fused last layer) weight[:][j]; a
    layer of more than 16 inputs flat, by groups of units (cgen.pack_long)."""
    src = tiny_source(sizes=sizes)
    layers = src.network.layers
    text = render(src, None, cgen.Options())[0]["policy.c"]
    fused = layers[-1].n_out <= cgen.FUSE_MAX_OUT
    for i, layer in enumerate(layers[:-1] if fused else layers):
        n_fused = layers[-1].n_out if fused and i == len(layers) - 2 else 0
        if layer.n_in > cgen.UNROLL_MAX:
            b, w, v = _unpack_long(_c_array(text, f"policy_l{i}"), layer.n_in, layer.n_out,
                                   n_fused)
            assert np.array_equal(_bits(b), _bits(layer.bias))
            assert np.array_equal(_bits(w), _bits(layer.weight))
            if n_fused:
                assert np.array_equal(_bits(v), _bits(layers[-1].weight.T))
            continue
        rows = _c_array(text, f"policy_l{i}").reshape(layer.n_out, -1)
        assert np.array_equal(_bits(rows[:, 0]), _bits(layer.bias))
        assert np.array_equal(_bits(rows[:, 1:1 + layer.n_in]), _bits(layer.weight))
        if n_fused:
            assert np.array_equal(_bits(rows[:, 1 + layer.n_in:]), _bits(layers[-1].weight.T))
        else:
            assert rows.shape[1] == 1 + layer.n_in
    if fused:
        assert np.array_equal(_bits(_c_array(text, f"policy_b{len(layers) - 1}")),
                              _bits(layers[-1].bias))


def test_c_float_roundtrip_special_values():
    """c_float writes subnormals, signed zeros, extremes exactly."""
    for v in [1e-45, -1e-45, 3.4028235e38, -0.0, 0.0, 1 / 3, np.float32(np.pi)]:
        lit = cgen.c_float(v)
        back = np.float32(float.fromhex(lit.rstrip("f")))
        assert back.view(np.uint32) == np.float32(v).view(np.uint32), lit


def _variants():
    yield "full-fast", render_tiny()
    yield "full-libm", render_tiny(math="libm")
    yield "full-prefix", render_tiny(prefix="cart")
    for act in ("relu", "tanh"):
        src = tiny_source(sizes=(6, 20, 8, 2), act=act)
        yield f"bare-{act}", render(src, None, cgen.Options())[0]
    yield "bare-wide-unfused", render(tiny_source(sizes=(20, 5, 7)), None, cgen.Options())[0]
    # one hidden layer wider than UNROLL_MAX, fused into the output (the 1x32 capacity actor)
    yield "bare-wide-fused", render(tiny_source(sizes=(10, 32, 1)), None, cgen.Options())[0]
    # long rows with a partial group, an odd number of inputs (a one-input step), ELU and tanh
    for act in ("elu", "tanh"):
        yield f"bare-long-{act}", render(tiny_source(sizes=(37, 21, 9), act=act), None,
                                         cgen.Options())[0]


@pytest.mark.slow
@pytest.mark.parametrize("name,files", list(_variants()), ids=lambda v: v if isinstance(v, str) else "")
def test_compiles_clean_everywhere(tmp_path, name, files):
    """gcc, clang and arm-none-eabi-gcc (M4F with and without the VLDM loads, M0+), and clang
    for the M4F, compile every variant with
    -std=c99 -Wall -Wextra -Wpedantic -Wdouble-promotion -Wconversion -Werror (and -Wvla);
    the source has no malloc, no VLA, no recursion marker, no non-const file-scope data."""
    for fname, text in files.items():
        (tmp_path / fname).write_text(text)
    c_file = next(f for f in files if f.endswith(".c"))
    src = files[c_file]
    assert not re.search(r"\b(malloc|calloc|realloc|alloca|free)\s*\(", src)
    assert not re.search(r"^(static )?(?!const)[a-z_]+ [a-z_0-9]+(\[[^\]]*\])* =", src, re.M), \
        "file-scope mutable data"
    flags = WARNINGS + ["-Wvla", "-O2", "-c", c_file, "-o", "out.o"]
    clang_m4f = ["clang", "--target=thumbv7em-none-eabihf", *M4F, "-ffreestanding"]
    for cmd in (["gcc"], ["clang"], ["arm-none-eabi-gcc", *M4F], ["arm-none-eabi-gcc", *M0P],
                ["arm-none-eabi-gcc", *M4F, "-DTP_NO_VLDM"],
                *([] if "libm" in name else [clang_m4f])):  # freestanding clang has no math.h
        res = subprocess.run(cmd + flags, cwd=tmp_path, capture_output=True, text=True)
        assert res.returncode == 0, f"{cmd[0]}: {res.stderr[:2000]}"
    if "libm" not in name:
        assert "#include <math.h>" not in src  # the fast variant needs no libm


def test_header_contract():
    """policy.h declares the contract API with its macros and types."""
    h = render_tiny()["policy.h"]
    for decl in ("#define POLICY_STATE_DIM 4u", "#define POLICY_IN_DIM 10u",
                 "#define POLICY_OUT_DIM 1u", "#define POLICY_OK 0", "#define POLICY_ERR_INPUT_NONFINITE (-1)",
                 "#define POLICY_ERR_OUTPUT_NONFINITE (-2)",
                 "} policy_ctx_t;", "void policy_init(policy_ctx_t *ctx);",
                 "int policy_step(policy_ctx_t *ctx, const float state[POLICY_STATE_DIM],\n"
                 "    float command[POLICY_OUT_DIM]);",
                 "int policy_infer(const float in[POLICY_IN_DIM], float out[POLICY_OUT_DIM]);",
                 "float policy_self_test(void);", "extern \"C\""):
        assert decl in h, decl
    bare = render(tiny_source(), None, cgen.Options())[0]["policy.h"]
    assert "policy_step" not in bare and "policy_infer" in bare


def test_torch_reference_of_tiny_network():
    """Network.to_torch reproduces the arrays exactly (the reference the vectors come from)."""
    src = tiny_source()
    mod = src.network.to_torch()
    assert torch.equal(mod[0].weight, torch.from_numpy(src.network.layers[0].weight))


def test_the_header_says_what_input_the_network_takes():
    """Issue 20 item 12: policy.h documents the input of that export: raw observations when a
    normaliser is folded in (VecNormalize, rsl_rl), the network input built from the measured
    state for a system export, the input as trained otherwise; never "already scaled" for an
    export that scales inside."""
    from export.network import InputStage

    src = tiny_source()
    system = render(src, full_policy(src, "cartpole", "both"), cgen.Options())[0]["policy.h"]
    bare = render(src, None, cgen.Options())[0]["policy.h"]
    rng = np.random.default_rng(1)
    layers = [(rng.normal(0, 0.7, (3, 10)), rng.normal(0, 0.3, 3), "elu"),
              (rng.normal(0, 0.7, (1, 3)), rng.normal(0, 0.3, 1), "none")]
    stage = InputStage(np.zeros(10, np.float32), np.ones(10, np.float32), 5.0,
                       what="VecNormalize (epsilon 1e-08, clip_obs 5)")
    normalised = Source("norm", make_network(layers, "norm", input_stage=stage), Path("n.zip"),
                        "0" * 64, 1234, 567, kind="sb3-zip")
    raw = render(normalised, None, cgen.Options())[0]["policy.h"]
    flat = {k: " ".join(v.replace(" * ", " ").split()) for k, v in
            {"system": system, "bare": bare, "raw": raw}.items()}
    assert "on raw observations (VecNormalize (epsilon 1e-08, clip_obs 5) is applied inside)" \
        in flat["raw"] and "not normalised (that is done here)" in flat["raw"]
    assert "builds from the measured state" in flat["system"]
    assert "not the measured state (policy_step and policy_act take that)" in flat["system"]
    assert "this export has no normalisation stage" in flat["bare"]
    assert all("already scaled" not in text for text in flat.values())
