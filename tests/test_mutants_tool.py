"""tools/mutants.py (the mutation-testing runner of ``make mutation``): snippet matching,
list validation. The mutation run itself is not part of the test suite."""

from __future__ import annotations

import importlib.util
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("emp_mutants_tool", REPO / "tools" / "mutants.py")
mutants = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = mutants  # (dataclasses look their module up)
_spec.loader.exec_module(mutants)

SOURCE = textwrap.dedent(
    """\
    def f(x):
        if x > 0:
            return 1

        return 0


    def g(x):
        if x > 0:
            return 2
    """
)


def _mutant(original: str, replacement: str) -> object:
    return mutants.Mutant(
        id="m", file="f.py", description="d", original=original, replacement=replacement,
        tests=("tests/test_x.py",),
    )  # fmt: skip


def test_lines_are_matched_at_their_indentation_and_replaced_re_indented():
    # the snippet's lines keep their relative indentation; a blank line matches a blank one
    m = _mutant("if x > 0:\n    return 1\n\nreturn 0\n", "if x < 0:\n    return 1\n\nreturn 2\n")
    out, line = mutants.apply_mutant(SOURCE, m)
    assert line == 2
    assert out == SOURCE.replace(
        "if x > 0:\n        return 1\n\n    return 0", "if x < 0:\n        return 1\n\n    return 2"
    )
    removed, _ = mutants.apply_mutant(SOURCE, _mutant("return 2\n", ""))
    assert "return 2" not in removed and removed.count("\n") == SOURCE.count("\n") - 1


def test_a_snippet_found_twice_or_not_at_all_is_an_error():
    with pytest.raises(mutants.MutantListError, match=r"found 2 times in f.py \(lines 2, 9\)"):
        mutants.apply_mutant(SOURCE, _mutant("if x > 0:\n", "if x >= 0:\n"))
    with pytest.raises(mutants.MutantListError, match="found 0 times"):
        mutants.apply_mutant(SOURCE, _mutant("if x < 0:\n", "pass\n"))
    # whole lines only: a part of a line does not match
    with pytest.raises(mutants.MutantListError, match="found 0 times"):
        mutants.apply_mutant(SOURCE, _mutant("x > 0:\n", "x < 0:\n"))
    # one common indentation: lines at other relative indents do not match
    with pytest.raises(mutants.MutantListError, match="found 0 times"):
        mutants.apply_mutant(SOURCE, _mutant("if x > 0:\nreturn 1\n", "pass\n"))


def test_the_list_is_validated(tmp_path):
    path = tmp_path / "m.yaml"
    path.write_text("- {id: a, file: f.py, description: d, original: x, replacement: y}\n")
    with pytest.raises(mutants.MutantListError, match=r"lacks \['tests'\]"):
        mutants.load_mutants(path)
    entry = "{id: a, file: f.py, description: d, original: x, replacement: y, tests: [t.py]}"
    path.write_text(f"- {entry}\n- {entry}\n")
    with pytest.raises(mutants.MutantListError, match="duplicate mutant id 'a'"):
        mutants.load_mutants(path)
    path.write_text(f"- {entry[:-1]}, colour: red}}\n")
    with pytest.raises(mutants.MutantListError, match="unknown keys"):
        mutants.load_mutants(path)


def test_the_shipped_list_loads_and_names_existing_files():
    ms = mutants.load_mutants(REPO / "tools" / "mutants.yaml")
    assert len(ms) >= 30
    assert sum(m.issue == 18 for m in ms) == 6  # the table of issue 18
    for m in ms:
        assert (REPO / m.file).is_file(), m.id
        for t in m.tests:
            assert (REPO / t.split("::")[0]).is_file(), (m.id, t)
