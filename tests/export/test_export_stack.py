"""The one stack analyser (export/stack.py), used by the export's cost report and the firmware's
M4F report."""
from __future__ import annotations

import pytest

from export.measure.stack import Function, StackError, external_calls, read_callgraph, worst_stack


def test_stack_analysis_refuses_recursion_and_indirect_calls():
    """worst_stack sums frames along the deepest path, and refuses recursion and indirect calls."""
    graph = {"a": Function(8, {"b", "c"}), "b": Function(16, {"d"}), "c": Function(100),
             "d": Function(200)}
    # a -> b -> d = 8 + 16 + 200 = 224 beats a -> c = 108
    assert worst_stack(graph, "a") == (224, ["a", "b", "d"])
    graph["d"].callees = {"a"}
    with pytest.raises(StackError, match="recursion"):
        worst_stack(graph, "a")
    with pytest.raises(StackError, match="indirect"):
        worst_stack({"a": Function(8, {"<indirect>"})}, "a")


def test_callgraph_of_gcc_and_external_calls(tmp_path):
    """A -fcallgraph-info file as GCC writes it: static functions under 'file.c:name', library
    callees without a frame; they count 0 and are listed as external."""
    (tmp_path / "policy.ci").write_text(
        'graph: { title: "policy.c"\n'
        'node: { title: "policy_step" label: "policy_step\\npolicy.c:3:5\\n24 bytes (static)'
        '\\n0 dynamic objects" }\n'
        'node: { title: "policy.c:policy_network" label: "policy_network\\npolicy.c:9:13\\n'
        '40 bytes (static)\\n0 dynamic objects" }\n'
        'node: { title: "expm1f" label: "expm1f\\n<built-in>" shape : ellipse }\n'
        'edge: { sourcename: "policy_step" targetname: "policy.c:policy_network" }\n'
        'edge: { sourcename: "policy.c:policy_network" targetname: "expm1f" }\n}\n')
    funcs = read_callgraph(tmp_path)
    assert worst_stack(funcs, "policy_step") == (64, ["policy_step", "policy_network"])
    assert external_calls(funcs, "policy_step") == ["expm1f"]
    (tmp_path / "policy.ci").write_text(
        'node: { title: "f" label: "f\\nx.c:1:1\\n16 bytes (dynamic)\\n0 dynamic objects" }\n')
    with pytest.raises(StackError, match="dynamic"):
        read_callgraph(tmp_path)
