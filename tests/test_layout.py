"""The package's layering: no import cycles among pdlib's modules (lazy imports included), and
no import that points up the pipeline (body -> sim -> rl -> evaluation -> policyset -> diffusion
-> figures)."""

import importlib.util
from pathlib import Path


def _tool():
    path = Path(__file__).resolve().parent.parent / "tools" / "import_graph.py"
    spec = importlib.util.spec_from_file_location("import_graph", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_no_import_cycles_and_no_upward_imports():
    mod = _tool()
    g = mod.graph()
    assert "sim.env" in g and "cli" in g and len(g) > 30
    assert {mod.stage(m) for m in g} == set(mod.STAGES)  # every module sits in a known stage
    assert mod.cycles(g) == []
    assert mod.upward(g) == []
    assert "cli" not in g["policyset.builder"] and "evaluation.evaluate" not in g["evaluation.metrics"]
    assert "sim.gym_env" not in g["sim.env"] and "figures" not in mod.package_graph(g)["diffusion"]
    # the checks themselves can fail
    assert mod.cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]
    assert mod.upward({"body.x": {"sim.env"}, "sim.env": {"body.x"}}) == [("body.x", "sim.env")]


def test_every_subpackage_has_a_docstring_naming_its_stage():
    root = Path(__file__).resolve().parent.parent / "pdlib"
    for st in ("body", "sim", "rl", "evaluation", "policyset", "diffusion", "figures"):
        doc = (root / st / "__init__.py").read_text()
        assert doc.startswith('"""Stage'), st
