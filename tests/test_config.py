import pytest

from pdlib.config import atomic_path, get_profile


def test_atomic_path_replaces_on_success_and_keeps_old_on_failure(tmp_path):
    p = tmp_path / "sub" / "out.txt"
    with atomic_path(p) as tmp:
        assert tmp.parent == p.parent and tmp.suffix == ".txt" and tmp != p
        tmp.write_text("one")
    assert p.read_text() == "one"
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half-writ")
            raise RuntimeError("killed mid-write")
    assert p.read_text() == "one"  # nothing already written is lost
    assert sorted(x.name for x in p.parent.iterdir()) == ["out.txt"]  # no temp file left


def test_profile_errors():
    assert get_profile("quick") == "quick"
    with pytest.raises(ValueError, match="PDLIB_PROFILE"):
        get_profile("huge")
