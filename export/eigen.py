"""The Eigen C++ variant: ``policy_eigen.hpp``, one header with fixed-size Eigen matrices and
the semantics of policy.c (same wrap, same approximations, same error handling).

Fixed sizes everywhere, so nothing allocates: build with ``-DEIGEN_NO_MALLOC`` to have Eigen
assert that (the tests and the bench do, on the host and with arm-none-eabi-g++). The helper
math is the C text of ``export.fastmath``, made ``inline`` in a namespace (GCC and Clang define
union type punning in C++ too). Needs C++17 (hex-float literals).
"""
from __future__ import annotations

from export import cgen, fastmath, stages
from export.network import Network


def _matrix(rows: int, cols: int) -> str:
    order = "Eigen::RowMajor" if cols > 1 else "Eigen::ColMajor"  # Eigen's rule for vectors
    return f"Eigen::Matrix<float, {rows}, {cols}, {order}>"


def header(net: Network, full: cgen.FullPolicy | None, vec: cgen.Vectors, banner: cgen.Banner,
           opt: cgen.Options) -> str:
    p = opt.prefix
    ns = f"{p}_eigen"
    guard = f"{p.upper()}_EIGEN_HPP"
    acts = cgen.activations(net)
    aug, calls = ("", {})
    if full is not None:
        aug, calls = cgen._augment_code(p, full, opt.math)
    needed = cgen.needed_helpers(full, acts, calls, opt.math)
    helpers = fastmath.c_source(p, needed).replace("static float", "static inline float")
    helpers = helpers.replace("static void", "static inline void")
    if opt.math == "libm":
        helpers += (f"\n#define {p}_sinf std::sin\n#define {p}_cosf std::cos\n"
                    f"#define {p}_expm1f std::expm1\n#define {p}_tanhf std::tanh\n")
    acts_text = "".join(cgen._activation_fn(p, a, opt.math) for a in acts).replace(
        "static float", "static inline float")
    out = [banner.text(f"{p}_eigen.hpp"), f"#ifndef {guard}\n#define {guard}\n\n",
           stages.FAST_MATH_GUARD,
           "#include <Eigen/Core>\n#include <stdint.h>\n",
           "#include <cmath>\n" if opt.math == "libm" else "", "\n",
           f"namespace {ns} {{\n\n",
           f"constexpr int kInDim = {net.n_in};\nconstexpr int kOutDim = {net.n_out};\n"]
    if full is not None:
        out.append(f"constexpr int kStateDim = {full.system.n_state};\n")
    out += ["constexpr int kOk = 0;\nconstexpr int kErrNonFinite = -1;\nconstexpr int kErrRange = -2;\n",
            f"using InVec = Eigen::Matrix<float, {net.n_in}, 1>;\n",
            f"using OutVec = Eigen::Matrix<float, {net.n_out}, 1>;\n"]
    if full is not None:
        out.append(f"using StateVec = Eigen::Matrix<float, {full.system.n_state}, 1>;\n")
    out.append("\nnamespace detail {\n" + helpers + acts_text + "\n")
    out.append("/* Weights, bit-exact, row-major [out][in] as torch.nn.Linear.weight. */\n")
    for i, layer in enumerate(net.layers):
        out.append(f"static const float w{i}[{layer.n_out * layer.n_in}] = {{\n"
                   f"{cgen.c_array(layer.weight.ravel())}\n}};\n")
        out.append(f"static const float b{i}[{layer.n_out}] = {{\n{cgen.c_array(layer.bias)}\n}};\n")
    for name, _, arr in stages.arrays(net):
        out.append(f"static const float {name}[{arr.size}] = {{\n{cgen.c_array(arr)}\n}};\n")
    for name, arr in (("tv_in", vec.infer_in), ("tv_out", vec.infer_out), ("tv_state", vec.state),
                      ("tv_prev", vec.prev_action), ("tv_command", vec.command)):
        if arr is not None:
            out.append(f"static const float {name}[{arr.size}] = {{\n{cgen.c_array(arr.ravel())}\n}};\n")
    out.append("}  // namespace detail\n\n")
    # network
    body = ["/* Forward pass without checks. */\n",
            "inline OutVec network(const InVec &in)\n{\n"]
    src = "in"
    if net.input_stage is not None:  # the same float operations as policy.c's input stage
        clip = net.input_stage.clip
        v = "v" if clip is None else stages.clamp("v", cgen.c_float(-clip), cgen.c_float(clip))
        body.append("    InVec xn;\n    for (int k = 0; k < kInDim; ++k) {\n"
                    "        const float v = (in[k] - detail::in_mean[k]) * detail::in_inv_std[k];\n"
                    f"        xn[k] = {v};\n    }}\n")
        src = "xn"
    for i, layer in enumerate(net.layers):
        mat = _matrix(layer.n_out, layer.n_in)
        vecty = f"Eigen::Matrix<float, {layer.n_out}, 1>"
        body.append(f"    const Eigen::Map<const {mat}> W{i}(detail::w{i});\n"
                    f"    const Eigen::Map<const {vecty}> B{i}(detail::b{i});\n")
        expr = f"W{i} * {src} + B{i}"
        if layer.activation != "none":
            expr = (f"({expr}).unaryExpr([](float v) {{ return detail::{p}_act_{layer.activation}"
                    f"(v); }})")
        body.append(f"    const {vecty} h{i} = {expr};\n")
        src = f"h{i}"
    st = net.output_stage
    if st is not None:
        value = "y[j] * detail::out_scale[j] + detail::out_offset[j]" if st.affine else "y[j]"
        clamp = stages.clamp("a", "detail::out_low[j]", "detail::out_high[j]")
        body.append(f"    OutVec y = {src};\n    for (int j = 0; j < kOutDim; ++j) {{\n"
                    f"        const float a = {value};\n        y[j] = {clamp};\n    }}\n")
        src = "y"
    body.append(f"    return {src};\n}}\n\n")
    out += body
    out.append("""/* out = the network's mean head; kOk, or an error code with out = 0. */
inline int infer(const InVec &in, OutVec &out)
{
    if (!in.allFinite()) {
        out.setZero();
        return kErrNonFinite;
    }
    out = network(in);
    if (!out.allFinite()) {
        out.setZero();
        return kErrRange;
    }
    return kOk;
}
""")
    if full is not None:
        scale = ", ".join(cgen.c_float(v) for v in full.system.action_scale)
        aug_cpp = aug.replace(f"{p}_wrap_angle(", f"detail::{p}_wrap_angle(")
        for n in fastmath.PROVIDES + ("sincosf",):
            aug_cpp = aug_cpp.replace(f"{p}_{n}(", f"detail::{p}_{n}(")
        out.append(f"""
/* Caller-owned controller state: the last action applied (0 after an error). */
struct Ctx {{
    OutVec prev_action = OutVec::Zero();
}};

inline void init(Ctx &ctx)
{{
    ctx.prev_action.setZero();
}}

inline OutVec action_scale()
{{
    OutVec s;
    s << {scale};
    return s;
}}

/* Same as policy_act(): action in [-1, 1] from the raw state and the previous action. */
inline int act(const StateVec &state, const OutVec &prev_action, OutVec &action)
{{
    InVec nn_in;
    if (!state.allFinite() || !prev_action.allFinite()) {{
        action.setZero();
        return kErrNonFinite;
    }}
    {{
{aug_cpp.rstrip()}
    }}
    action = network(nn_in);
    if (!action.allFinite()) {{
        action.setZero();
        return kErrRange;
    }}
    action = action.cwiseMax(-1.0f).cwiseMin(1.0f);
    return kOk;
}}

/* Same as policy_step(): raw state -> clipped command; updates ctx.prev_action. */
inline int step(Ctx &ctx, const StateVec &state, OutVec &command)
{{
    OutVec action;
    const int rc = act(state, ctx.prev_action, action);
    ctx.prev_action = action;
    command = action.cwiseProduct(action_scale());
    return rc;
}}
""")
    n_vec = len(vec.infer_in)
    st = ""
    if full is not None:
        st = f"""
    for (int v = 0; v < {len(vec.state)}; ++v) {{
        OutVec a;
        if (act(Eigen::Map<const StateVec>(detail::tv_state + v * kStateDim),
                Eigen::Map<const OutVec>(detail::tv_prev + v * kOutDim), a) != kOk) {{
            return 3e38f;
        }}
        const OutVec want = Eigen::Map<const OutVec>(detail::tv_command + v * kOutDim);
        worst = std::max(worst, (a.cwiseProduct(action_scale()) - want).cwiseAbs().maxCoeff());
    }}"""
    out.append(f"""
/* Worst absolute difference over the embedded test vectors (3e38 on an error). */
inline float self_test()
{{
    float worst = 0.0f;
    for (int v = 0; v < {n_vec}; ++v) {{
        OutVec y;
        if (infer(Eigen::Map<const InVec>(detail::tv_in + v * kInDim), y) != kOk) {{
            return 3e38f;
        }}
        const OutVec want = Eigen::Map<const OutVec>(detail::tv_out + v * kOutDim);
        worst = std::max(worst, (y - want).cwiseAbs().maxCoeff());
    }}{st}
    return worst;
}}

}}  // namespace {ns}

#endif  // {guard}
""")
    return "".join(out)


EIGEN_INCLUDE = "/usr/include/eigen3"
CXX_FLAGS = ["-std=c++17", "-O2", "-DEIGEN_NO_MALLOC", "-isystem", EIGEN_INCLUDE, "-Wall",
             "-Wextra", "-Wpedantic", "-Werror"]

DRIVER = r"""// Parity driver for PFX_eigen.hpp (export/eigen.py): rows of floats in, rows out.
#include <cstdio>
#include <vector>
#include "PFX_eigen.hpp"

int main(int argc, char **argv)
{
    using namespace PFX_eigen;
    if (argc != 3) {
        return 2;
    }
    std::FILE *in = std::fopen(argv[1], "rb");
    std::FILE *out = std::fopen(argv[2], "wb");
    if (in == nullptr || out == nullptr) {
        return 2;
    }
    float row[ROW_IN];
    float res[ROW_OUT];
    float worst = self_test();
    std::fwrite(&worst, sizeof worst, 1, out);
    while (std::fread(row, sizeof(float), ROW_IN, in) == ROW_IN) {
        OutVec y;
        int rc;
#if FULL
        rc = act(Eigen::Map<const StateVec>(row), Eigen::Map<const OutVec>(row + kStateDim), y);
#else
        rc = infer(Eigen::Map<const InVec>(row), y);
#endif
        for (int k = 0; k < kOutDim; ++k) {
            res[k] = y[k];
        }
        res[kOutDim] = static_cast<float>(rc);
        std::fwrite(res, sizeof(float), ROW_OUT, out);
    }
    std::fclose(in);
    std::fclose(out);
    return 0;
}
"""


def build_driver(export_dir, workdir, cxx: str = "g++"):
    """Compile the host parity driver (assertions on, so EIGEN_NO_MALLOC would abort)."""
    import json
    import shutil
    import subprocess
    from pathlib import Path

    from export.network import ExportError

    export_dir, workdir = Path(export_dir), Path(workdir)
    m = json.loads((export_dir / "export.json").read_text())
    p, full = m["prefix"], m["full_policy"]
    workdir.mkdir(parents=True, exist_ok=True)
    shutil.copy(export_dir / f"{p}_eigen.hpp", workdir)
    n_in, n_out = m["sizes"][0], m["sizes"][-1]
    row_in = "kStateDim + kOutDim" if full else "kInDim"
    src = DRIVER.replace("PFX", p).replace("ROW_IN", f"({row_in})").replace(
        "ROW_OUT", "(kOutDim + 1)").replace("#if FULL", f"#if {int(full)}")
    (workdir / "driver.cpp").write_text(src)
    exe = workdir / "driver"
    res = subprocess.run([cxx, *CXX_FLAGS, "driver.cpp", "-o", "driver"], cwd=workdir,
                         capture_output=True, text=True)
    if res.returncode != 0:
        raise ExportError(f"Eigen driver build failed: {(res.stderr or res.stdout).splitlines()[0]}")
    del n_in, n_out
    return exe


def run_driver(exe, rows):
    """(self-test worst difference, outputs (N, n_out), rc (N,))."""
    import subprocess
    import tempfile
    from pathlib import Path

    import numpy as np

    rows = np.ascontiguousarray(rows, dtype=np.float32)
    with tempfile.TemporaryDirectory() as d:
        src, dst = Path(d) / "in.bin", Path(d) / "out.bin"
        rows.tofile(src)
        subprocess.run([str(exe), str(src), str(dst)], check=True)
        raw = np.fromfile(dst, dtype=np.float32)
    worst, body = float(raw[0]), raw[1:].reshape(len(rows), -1)
    return worst, body[:, :-1], body[:, -1].astype(int)


ARM_CXX_FLAGS = ["-std=c++17", "-O2", "-DEIGEN_NO_MALLOC", "-isystem", EIGEN_INCLUDE,
                 "-fno-exceptions", "-fno-rtti", "-Wall", "-Wextra", "-Werror",
                 "-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]


def arm_compile(export_dir, workdir) -> dict:
    """Compile a translation unit that uses the header with arm-none-eabi-g++; returns the
    undefined symbols of the object (proof that nothing allocates: no malloc/new)."""
    import json
    import shutil
    import subprocess
    from pathlib import Path

    from export.network import ExportError

    export_dir, workdir = Path(export_dir), Path(workdir)
    m = json.loads((export_dir / "export.json").read_text())
    p = m["prefix"]
    workdir.mkdir(parents=True, exist_ok=True)
    shutil.copy(export_dir / f"{p}_eigen.hpp", workdir)
    call = (f"{p}_eigen::Ctx ctx;\n    {p}_eigen::StateVec s = {p}_eigen::StateVec::Map(in);\n"
            f"    {p}_eigen::OutVec c;\n    int rc = {p}_eigen::step(ctx, s, c);\n"
            f"    out[0] = c[0];\n    return rc + ({p}_eigen::self_test() > 1e-5f);")
    if not m["full_policy"]:
        call = (f"{p}_eigen::OutVec y;\n    int rc = {p}_eigen::infer("
                f"{p}_eigen::InVec::Map(in), y);\n    out[0] = y[0];\n"
                f"    return rc + ({p}_eigen::self_test() > 1e-5f);")
    (workdir / "use.cpp").write_text(f'#include "{p}_eigen.hpp"\n'
                                     f'extern "C" int eigen_step(const float *in, float *out);\n'
                                     f'int eigen_step(const float *in, float *out)\n{{\n    {call}\n}}\n')
    res = subprocess.run(["arm-none-eabi-g++", *ARM_CXX_FLAGS, "-c", "use.cpp", "-o", "use.o"],
                         cwd=workdir, capture_output=True, text=True)
    if res.returncode != 0:
        raise ExportError(f"arm-none-eabi-g++ build of the Eigen header failed: "
                          f"{(res.stderr or res.stdout).splitlines()[0]}")
    nm = subprocess.run(["arm-none-eabi-nm", "-u", "use.o"], cwd=workdir, capture_output=True,
                        text=True, check=True).stdout.split()
    size = subprocess.run(["arm-none-eabi-size", "-B", "use.o"], cwd=workdir,
                          capture_output=True, text=True, check=True).stdout.splitlines()[1].split()
    return {"undefined": [s for s in nm if s != "U"], "text": int(size[0])}
