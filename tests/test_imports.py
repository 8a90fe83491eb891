"""No module of the project is in an import cycle (the import contracts in pyproject.toml hold the layering; this
holds the rest). Function-level imports count: a cycle through them is as hard to read as any other."""
from __future__ import annotations

import grimp

PACKAGES = ("world", "robot_agent", "tools")


def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The strongly connected components of more than one module (and modules that import themselves)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]   # Tarjan, iteratively
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            module, imported = work[-1]
            for other in imported:
                if other not in index:
                    index[other] = low[other] = len(index)
                    stack.append(other)
                    on_stack.add(other)
                    work.append((other, iter(sorted(graph.find_modules_directly_imported_by(other)))))
                    break
                if other in on_stack:
                    low[module] = min(low[module], index[other])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[module])
                if low[module] == index[module]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == module:
                            break
                    if len(component) > 1 or graph.direct_import_exists(importer=module, imported=module):
                        cycles.append(sorted(component))
    return cycles


def test_no_module_of_the_project_is_in_an_import_cycle():
    graph = grimp.build_graph(*PACKAGES)
    assert {m.split(".")[0] for m in graph.modules} == set(PACKAGES)
    assert import_cycles(graph) == []


def test_the_check_finds_a_cycle():
    graph = grimp.ImportGraph()
    for importer, imported in [("p.cli", "p.spawn"), ("p.spawn", "p.session"), ("p.session", "p.cli"),
                               ("p.cli", "p.args"), ("p.analysis", "p.args")]:
        graph.add_import(importer=importer, imported=imported)
    assert import_cycles(graph) == [["p.cli", "p.session", "p.spawn"]]
