"""Print which pdlib modules each pdlib module imports (top-level and inside functions), the
imports between the stage subpackages, the import cycles, and any import that points *up* the
pipeline (:data:`STAGES`). ``python tools/import_graph.py`` (exit 1 on a cycle or an upward import)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parent.parent / "pdlib"

STAGES = ("config", "body", "sim", "rl", "evaluation", "policyset", "diffusion", "figures", "bench", "cli")
"""pdlib's layers, bottom to top: a module may import only from its own layer or below."""


def modules() -> dict[str, Path]:
    """``{"sim.env": path, "cli": path, ...}``: every module of the package (no ``__init__``)."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).with_suffix("")
        if rel.name in ("__init__", "__main__") or "data" in rel.parts:
            continue
        out[".".join(rel.parts)] = path
    return out


def imports_of(path: Path, known: set[str]) -> set[str]:
    """Modules of ``known`` imported anywhere in the file: ``from pdlib.pkg import mod``,
    ``from pdlib.pkg.mod import x``, ``import pdlib.pkg.mod``, ``from pdlib import mod``."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and (node.module == "pdlib" or node.module.startswith("pdlib.")):
            base = node.module[len("pdlib."):] if node.module != "pdlib" else ""
            if base in known:
                out.add(base)
            for a in node.names:
                name = f"{base}.{a.name}" if base else a.name
                if name in known:
                    out.add(name)
        elif isinstance(node, ast.Import):
            out |= {a.name[len("pdlib."):] for a in node.names if a.name[len("pdlib."):] in known}
    return out


def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imports_of(p, set(mods)) - {m} for m, p in mods.items()}


def stage(mod: str) -> str:
    return mod.split(".")[0]


def upward(g: dict[str, set[str]]) -> list[tuple[str, str]]:
    """``(importer, imported)`` pairs where the imported module sits in a higher layer."""
    rank = {s: i for i, s in enumerate(STAGES)}
    return sorted((m, d) for m, deps in g.items() for d in deps if rank[stage(d)] > rank[stage(m)])


def package_graph(g: dict[str, set[str]]) -> dict[str, set[str]]:
    """``{stage: stages it imports}``."""
    out: dict[str, set[str]] = {s: set() for s in STAGES}
    for m, deps in g.items():
        out[stage(m)] |= {stage(d) for d in deps} - {stage(m)}
    return out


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
        print(f"{m:26s} -> {', '.join(sorted(deps)) or '-'}")
    print("\nstages (bottom to top):")
    for st, deps in package_graph(g).items():
        print(f"  {st:11s} -> {', '.join(s for s in STAGES if s in deps) or '-'}")
    cyc, up = cycles(g), upward(g)
    print("cycles:", cyc if cyc else "none")
    print("upward imports:", up if up else "none")
    sys.exit(1 if cyc or up else 0)
