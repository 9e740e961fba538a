"""Resuming a search from its journal (issue 29: two different attempt-budget runs,
resumed, give the same k, sets and vertices as one run given the larger budget)."""

import gzip
import json

import pytest
from conftest import merge_search, same_answer

from fabshell.errors import InputError
from fabshell.io.journal import JOURNAL_FILE, read_journal, write_journal


def _same(a, b) -> None:
    same_answer(a, b)
    assert [r.k for r in a.records] == [r.k for r in b.records]


def _journal_of(result, folder):
    folder.mkdir()
    write_journal(folder / JOURNAL_FILE, result.journal)
    return read_journal(folder)


def test_two_budgets_resumed_give_the_one_run_answer_to_the_bit(tmp_path):
    """c2-192 with a budget of 400 attempts in one run (2 workers), and as a run of
    120 (1 worker) or of 250 (2 workers) resumed from its journal on disk to 150
    (with the other number of workers): the same k, sets, correspondences,
    vertices and bevels to the bit.  The resumed runs replay the journal's failed
    attempts and optimize its kept ones again."""
    budget = 400
    whole = merge_search("c2-192", workers=2, max_attempts=budget).run()
    assert whole.extra["final_pass"]["attempts"] == budget  # the budget cut it
    ks = []
    for first, w1, w2 in ((120, 1, 2), (250, 2, 1)):
        part = merge_search("c2-192", workers=w1, max_attempts=first).run()
        assert part.k >= whole.k and len(part.journal.entries) == first
        ks.append(part.k)
        journal = _journal_of(part, tmp_path / f"run-{first}")
        resumed = merge_search("c2-192", workers=w2, max_attempts=budget).run(resume=journal)
        _same(resumed, whole)
        s = resumed.journal.summary()
        kept = sum(e.kept is not None for e in journal.entries)
        assert s == {
            "journal_attempts": first,
            "replayed_failed": first - kept,
            "recomputed_kept": kept,
            "departed_at": None,
        }
        assert 0 < kept < first
        assert len(resumed.journal.entries) == budget
    assert max(ks) > whole.k  # a resumed run went on merging


def test_a_journal_of_other_parameters_is_refused_and_a_changed_one_is_left(tmp_path):
    """A journal of another tolerance is refused by name; one whose kept state does not
    match what the attempt gives again (edited here) is left at that attempt, and the
    search optimizes from there: the answer is still the one-run answer."""
    part = merge_search("c2-48", workers=1, max_attempts=12).run()
    journal = _journal_of(part, tmp_path / "part")
    with pytest.raises(InputError, match="another shell, other search parameters"):
        merge_search("c2-48", workers=1, max_attempts=30, tol_congruence_mm=3.0).run(resume=journal)
    doc = json.loads(gzip.open(tmp_path / "part" / JOURNAL_FILE, "rt").read())
    i = next(i for i, e in enumerate(doc["entries"]) if e["kept"] and i > 0)
    doc["entries"][i]["kept"] = "0" * 32
    (tmp_path / "edited").mkdir()
    with gzip.open(tmp_path / "edited" / JOURNAL_FILE, "wt") as fh:
        json.dump(doc, fh)
    resumed = merge_search("c2-48", workers=1, max_attempts=30).run(
        resume=read_journal(tmp_path / "edited")
    )
    assert resumed.journal.summary()["departed_at"] == i
    _same(resumed, merge_search("c2-48", workers=1, max_attempts=30).run())


def test_run_resume_writes_the_one_run_package(tmp_path, capsys):
    """``fabshell run --resume PACKAGE --force`` into the same folder: the optimized
    mesh of the one-run package byte for byte, and the manifest says what it replayed;
    a package without a journal is named and nothing is written."""
    from fabshell.cli import main

    base = ["run", "c2-48", "--no-brep", "--quiet"]
    first, direct = tmp_path / "first", tmp_path / "direct"
    assert main([*base, "--max-attempts", "15", "--out", str(first)]) == 0
    assert (first / JOURNAL_FILE).is_file()
    args = [*base, "--max-attempts", "40", "--resume", str(first), "--out", str(first), "--force"]
    assert main(args) == 0
    assert main([*base, "--max-attempts", "40", "--out", str(direct)]) == 0
    opt = "mesh/optimized.obj"
    assert (first / opt).read_bytes() == (direct / opt).read_bytes()
    man = json.loads((first / "manifest.json").read_text())
    assert man["k_search_resumed"]["journal_attempts"] == 15
    assert json.loads((direct / "manifest.json").read_text())["k_search_resumed"] is None
    (first / JOURNAL_FILE).unlink()
    never = tmp_path / "never"
    assert main([*base, "--resume", str(first), "--out", str(never)]) == 2
    assert JOURNAL_FILE in capsys.readouterr().err and not never.exists()
