"""Print which pdlib modules each pdlib module imports (top-level and inside functions) and
the import cycles among them. ``python tools/import_graph.py`` (exit 1 if there is a cycle)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "pdlib"


def imports_of(path: Path) -> set[str]:
    """pdlib modules imported anywhere in the file (``from pdlib import x``, ``from pdlib.x import``,
    ``import pdlib.x``)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "pdlib":
                out |= {a.name for a in node.names}
            elif node.module.startswith("pdlib."):
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("pdlib.")}
    return out


def graph() -> dict[str, set[str]]:
    mods = {p.stem for p in PKG.glob("*.py") if p.stem not in ("__init__", "__main__")}
    return {m: (imports_of(PKG / f"{m}.py") & mods) - {m} for m in sorted(mods)}


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, k = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = k[0]
        k[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in g:
        if v not in index:
            visit(v)
    return out


if __name__ == "__main__":
    g = graph()
    for m, deps in g.items():
        print(f"{m:16s} -> {', '.join(sorted(deps)) or '-'}")
    cyc = cycles(g)
    print("cycles:", cyc if cyc else "none")
    sys.exit(1 if cyc else 0)
