"""Refresh a set's tables in docs/policy-sets.md from its manifest, and print the per-motion
summary the README's set line quotes.

    python tools/set_docs.py motions            # rewrite the tables, print the summary
    python tools/set_docs.py motions --readme   # and put the summary in the README's line
    python tools/set_docs.py motions --check    # exit 1 if the tables are out of date

The tables are the block after the line "Made by `pdlib set status SET --markdown` ..." up to the
next heading; they are exactly what that command prints. The summary gives, for each motion type,
the range of its built seeds' fall rates over 256 rollouts (floor motions: their tracking error,
as `metrics.fall_rate` judges them), so that the README's line is made by code, not by hand.
"""

from __future__ import annotations

import argparse
import re
import sys
import textwrap
from pathlib import Path

from pdlib.policyset import builder

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "policy-sets.md"
README = ROOT / "README.md"


def summary(spec: builder.SetSpec, out: str | Path | None = None) -> str:
    """``N of M built; falls ...: walk a-b % (5 seeds), ...``, motion types in the spec's order."""
    man = builder.read_manifest(Path(out) if out else spec.default_out(), spec)
    by: dict[str, list[dict]] = {}
    # a set whose arms share motions (the ablation: a group's tag starts its jobs' names) names each arm's
    arms = {(j.motion, j.cnp, j.cnp_lambda) for j in spec.jobs}
    shared = len(arms) > len({j.motion for j in spec.jobs})
    for j in spec.jobs:
        key = f"{j.name.split('-')[0]} {j.motion}" if shared else j.motion
        by.setdefault(key, [])
        if j.name in man["jobs"]:
            by[key].append(man["jobs"][j.name])
    parts = []
    for motion, es in by.items():
        if not es:
            continue
        n = f"{len(es)} seed{'s' if len(es) > 1 else ''}" if not parts else str(len(es))
        notes = [n]
        if any(e.get("flagged") for e in es):
            notes.append("poorly converged")
        if all(e.get("fall_rate_defined", True) is False for e in es):
            t = [e["tracking_error"] for e in es]
            parts.append(f"{motion} {min(t):.3f}-{max(t):.3f} m tracking error ({', '.join(notes + ['a floor motion'])})")
        else:
            f = [100 * e["fall_rate"] for e in es]
            parts.append(f"{motion} {min(f):.1f}-{max(f):.1f} % ({', '.join(notes)})")
    done = sum(len(v) for v in by.values())
    return (f"{done} of {len(spec.jobs)} built; falls in {spec.eval.get('rollouts', 256)} rollouts, the range over "
            f"the seeds built: " + ", ".join(parts))


def refresh(text: str, name: str, table: str) -> str:
    """``text`` with the block after the set's "Made by" line replaced by ``table``."""
    pat = re.compile(rf"(Made by `pdlib set status {re.escape(name)} --markdown`[^\n]*\n\n)(.*?)(\n(?=## ))", re.S)
    if not pat.search(text):
        raise SystemExit(f"{DOCS.name}: no 'Made by `pdlib set status {name} --markdown`' block followed by a heading")
    return pat.sub(lambda m: m.group(1) + table + m.group(3), text, count=1)


def readme_line(text: str, name: str, line: str) -> str:
    """``text`` (the README) with the set's ``NAME (N of M built; ...`` summary, up to the ``;``
    that follows its last motion's parenthesis, replaced by ``line``, wrapped as a list item."""
    pat = re.compile(rf"{re.escape(name)} \(\d+ of \d+ built;.*?\)(?=[;)])", re.S)
    m = pat.search(text)
    if not m:
        raise SystemExit(f"{README.name}: no '{name} (N of M built; ...' line to update")
    start = text.rfind("\n", 0, m.start()) + 1
    prefix = text[start : m.start()]  # the item's text before the summary, on the same line
    wrapped = textwrap.fill(prefix + f"{name} ({line}", width=112, subsequent_indent="  ", break_on_hyphens=False)
    return text[:start] + wrapped + text[m.end() :]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("set", help="set name (pdlib/data/sets/SET.toml)")
    ap.add_argument("--check", action="store_true", help="only say whether the docs' tables are current")
    ap.add_argument("--readme", action="store_true", help="also write the summary into the README's line")
    a = ap.parse_args(argv)
    spec = builder.load_spec(a.set)
    text = DOCS.read_text()
    new = refresh(text, a.set, builder.report_markdown(spec))
    if a.check:
        print(f"{DOCS.name}: {a.set} tables {'current' if new == text else 'out of date'}")
        return int(new != text)
    if new != text:
        DOCS.write_text(new)
        print(f"{DOCS.name}: {a.set} tables rewritten")
    line = summary(spec)
    print(line)
    if a.readme:
        README.write_text(readme_line(README.read_text(), a.set, line))
        print(f"{README.name}: {a.set} line rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
