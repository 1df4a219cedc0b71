"""The package's layering: no import cycles among pdlib's modules (lazy imports included)."""

import importlib.util
from pathlib import Path


def test_no_import_cycles():
    path = Path(__file__).resolve().parent.parent / "tools" / "import_graph.py"
    spec = importlib.util.spec_from_file_location("import_graph", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    g = mod.graph()
    assert "env" in g and "cli" in g and len(g) > 20
    assert mod.cycles(g) == []
    assert "cli" not in g["sets"] and "evaluate" not in g["metrics"] and "gym_env" not in g["env"]
    assert mod.cycles({"a": {"b"}, "b": {"a"}, "c": set()}) == [["a", "b"]]  # the check itself can fail
