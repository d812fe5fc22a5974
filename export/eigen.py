"""The Eigen C++ variant: ``policy_eigen.hpp``, one header with fixed-size Eigen matrices and
the semantics of policy.c (same wrap, same approximations, same error handling).

Fixed sizes everywhere, so nothing allocates: build with ``-DEIGEN_NO_MALLOC`` to have Eigen
assert that (the tests and the bench do, on the host and with arm-none-eabi-g++). The helper
math is the C text of ``export.fastmath``, made ``inline`` in a namespace (GCC and Clang define
union type punning in C++ too). Needs C++17 (hex-float literals).
"""
from __future__ import annotations

from export import cgen, fastmath
from export.network import Network


def _matrix(rows: int, cols: int) -> str:
    order = "Eigen::RowMajor" if cols > 1 else "Eigen::ColMajor"  # Eigen's rule for vectors
    return f"Eigen::Matrix<float, {rows}, {cols}, {order}>"


def header(net: Network, full: cgen.FullPolicy | None, vec: cgen.Vectors, banner: cgen.Banner,
           opt: cgen.Options) -> str:
    p = opt.prefix
    ns = f"{p}_eigen"
    guard = f"{p.upper()}_EIGEN_HPP"
    acts = sorted({layer.activation for layer in net.layers} - {"none"})
    aug, calls = ("", {})
    if full is not None:
        aug, calls = cgen._augment_code(p, full, opt.math)
    needed = {"wrap_angle"} if full is not None and any(full.system.angle_state) else set()
    if opt.math == "fast":
        needed |= {n for n in calls if n in fastmath.PROVIDES}
        for a in acts:
            needed |= {"elu": {"expm1f"}, "tanh": {"tanhf"}}.get(a, set())
    helpers = fastmath.c_source(p, needed).replace("static float", "static inline float")
    if opt.math == "libm":
        helpers += (f"\n#define {p}_sinf std::sin\n#define {p}_cosf std::cos\n"
                    f"#define {p}_expm1f std::expm1\n#define {p}_tanhf std::tanh\n")
    acts_text = "".join(cgen._activation_fn(p, a, opt.math) for a in acts).replace(
        "static float", "static inline float")
    out = [banner.text(f"{p}_eigen.hpp"), f"#ifndef {guard}\n#define {guard}\n\n",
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
    for name, arr in (("tv_in", vec.infer_in), ("tv_out", vec.infer_out), ("tv_state", vec.state),
                      ("tv_prev", vec.prev_action), ("tv_command", vec.command)):
        if arr is not None:
            out.append(f"static const float {name}[{arr.size}] = {{\n{cgen.c_array(arr.ravel())}\n}};\n")
    out.append("}  // namespace detail\n\n")
    # network
    body = ["/* Forward pass without checks. */\n",
            "inline OutVec network(const InVec &in)\n{\n"]
    src = "in"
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
        for n in fastmath.PROVIDES:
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
