"""Reports (issue 5): the PNGs are real images, summary.md says what the manifest says,
`fabshell report` rebuilds them from the manifest alone, progress goes to stderr only on a
terminal and always to the package log."""

from __future__ import annotations

import io
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest

from fabshell.cli import main
from fabshell.core.colours import cluster_colours
from fabshell.core.progress import Progress

IMAGES = {
    "clusters_top.png": (700, 900),
    "search_curves.png": (800, 1100),
    "set_sizes.png": (700, 900),
    "view_3d.png": (700, 900),
}


def _read_png(path):
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return mpimg.imread(path)


@pytest.mark.parametrize("name", sorted(IMAGES))
def test_report_images_are_real_and_not_blank(c2_48_package, name):
    code, out, man = c2_48_package
    img = _read_png(out / "report" / name)
    assert img.shape[:2] == IMAGES[name]
    rgb = img[..., :3].reshape(-1, 3)
    # not blank: a real share of the pixels differ from the white page, in many colours
    inked = np.mean(np.any(rgb < 0.95, axis=1))
    assert inked > 0.03, f"{name}: only {inked:.1%} of the pixels are drawn"
    assert len(np.unique(np.round(rgb * 255).astype(int), axis=0)) > 50


def test_top_view_shows_every_mold_colour(c2_48_package):
    code, out, man = c2_48_package
    img = _read_png(out / "report" / "clusters_top.png")[..., :3]
    px = np.round(img.reshape(-1, 3) * 255).astype(int)
    colours = np.round(np.array(cluster_colours(man["k"])) * 255).astype(int)
    for i, c in enumerate(colours):
        n = int(np.sum(np.all(np.abs(px - c) <= 2, axis=1)))
        # every mold fills at least one element's worth of pixels (4 elements per mold at least)
        assert n > 500, f"mold M{i + 1:02d} colour {c} covers only {n} pixels"


def test_summary_tells_what_the_manifest_says(c2_48_package):
    code, out, man = c2_48_package
    text = (out / "report" / "summary.md").read_text(encoding="utf-8")
    assert text.startswith(f"# c2-48: {man['k']} molds for {man['N']} elements")
    assert "All tolerances met." in text
    m = man["metrics"]
    assert (
        f"| congruence of every solid vertex to its mold, mm | {m['congruence_error_mm']['value']:.4g} | 1 | yes |"
        in text
    )
    assert f"| planarity of faces, mm | {m['planarity_mm']['value']:.4g} | 0.5 | yes |" in text
    for c in man["clusters"]:
        assert f"| {c['id']} | {c['count']} |" in text
    assert sum(c["count"] for c in man["clusters"]) == man["N"]
    assert "The tolerance that kept k from being lower:" in text
    assert "not determined" not in text  # the c2-48 search does record failures below k_min
    # how many attempts the curves leave out: those without measured metrics
    search = man["search"]
    unmeasured = sum("volume_spread" not in (r.get("metrics") or {}) for r in search)
    assert f"- {len(search)} attempts recorded (see `search_curves.png`; {unmeasured} of" in text
    assert all(
        "not measured" in r["note"] or "degenerate" in r["note"] or "not built" in r["note"]
        for r in search
        if "volume_spread" not in (r.get("metrics") or {})
    )
    for stage in man["timings_s"]:
        assert f"| {stage} |" in text
    for img in IMAGES:
        assert f"]({img})" in text


def test_report_command_rebuilds_from_the_manifest(c2_48_package, tmp_path, capsys):
    code, out, man = c2_48_package
    copy = tmp_path / "pkg"
    shutil.copytree(out, copy)
    shutil.rmtree(copy / "report")
    assert main(["report", str(copy), "--quiet"]) == 0
    for name in [*IMAGES, "summary.md"]:
        assert (copy / "report" / name).stat().st_size > 1000
    assert (copy / "report" / "summary.md").read_text() == (
        out / "report" / "summary.md"
    ).read_text()
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert "no manifest.json" in capsys.readouterr().err


def test_progress_only_on_a_terminal_but_always_in_the_log():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    quiet_stream = io.StringIO()
    p = Progress(stream=quiet_stream, log_interval_s=0.0)  # not a terminal: nothing printed
    p("form finding: iteration 1")
    p.done("form finding done")
    assert quiet_stream.getvalue() == ""
    assert "form finding: iteration 1" in p.text() and "form finding done" in p.text()

    tty = Tty()
    p = Progress(stream=tty, min_interval_s=0.0)
    p("k search: k = 12")
    p.done("done")
    assert "\rk" not in tty.getvalue()  # time stamp first
    assert "k search: k = 12" in tty.getvalue() and tty.getvalue().endswith("\n")
    assert tty.getvalue().rstrip().endswith("done")

    off = Tty()
    p = Progress(enabled=False, stream=off)  # --quiet
    p("x")
    p.done("y")
    assert off.getvalue() == ""


def test_log_thins_each_kind_of_line_not_the_search_clock():
    # the search's clock ("[0 s of 120 s, ...]") is not part of a line's kind: a
    # "trying" line right after a "symmetry orbits" line is a new kind and is kept
    # however fast the machine (CI once ran c2-48's search inside one log interval)
    p = Progress(enabled=False, log_interval_s=1e9)
    p("k search [0 s of 120 s, 120 s left]: 12 symmetry orbits")
    p("k search [0 s of 120 s, 120 s left]: trying 11 molds (merge): least squares step 1")
    p("k search [0 s of 120 s, 120 s left]: trying 10 molds (merge): least squares step 1")
    p("k search [0 s of 120 s, 120 s left]: trying 10 molds (merge): least squares step 2")
    text = p.text()
    assert "12 symmetry orbits" in text and "trying 11 molds" in text
    assert "trying 10 molds" not in text  # the same kind inside the interval: thinned


def test_run_log_in_the_package_and_quiet_stderr(c2_48_package):
    code, out, man = c2_48_package
    log = (out / "fabshell.log").read_text(encoding="utf-8")
    for stage in (
        "form finding",
        "symmetry: g = 4",
        "]: 12 symmetry orbits",  # "k search [0 s of 120 s, 120 s left]: ..."
        "s left]: trying ",
        "package: 48 elements",
    ):
        assert stage in log, f"{stage!r} missing from fabshell.log"


def test_a_run_that_meets_no_tolerance_says_so(tmp_path, capsys):
    # prism bevels leave half the fold angle open at every contact: 0.001 rad cannot be met;
    # the joints open by the thickness x tan(fold) at the top, beyond joint + allowance
    out = tmp_path / "pkg"
    argv = ["run", "c2-48", "--bevel", "prism", "--tol-facing-rad", "0.001"]
    code = main([*argv, "--no-brep", "--max-seconds", "3", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 3 and "no k met every tolerance" in err and "facing_deviation_rad" in err
    import json

    man = json.loads((out / "manifest.json").read_text())  # the best package is still written
    assert not man["feasible"] and man["failing"] == ["facing_deviation_rad", "joints_open"]
    assert man["joints"]["failing"] == ["joints_open"]  # a criterion, kept by the search
    assert man["k_established"].startswith("no k met every tolerance")
    text = (out / "report" / "summary.md").read_text()
    assert "**NOT all tolerances met: facing_deviation_rad, joints_open**" in text
    assert "What failed: none could be met" in text and "> 0.001" in text
    assert "kept k from being lower" not in text


def test_a_missed_lower_bound_is_named_below_its_tolerance():
    """The bearing is a lower bound: missed, it is below its tolerance, not above
    (c2-12288's package: 0.362 of a side face where 0.5 is required)."""
    from fabshell.io.report import binding_tolerance

    man = {
        "k": 2618,
        "feasible": False,
        "failing": ["facing_deviation_rad", "joints_bearing", "joints_overlap"],
        "metrics": {
            "facing_deviation_rad": {"value": 0.04, "tolerance": 0.035, "pass": False},
            "joints_bearing": {"value": 0.362, "tolerance": 0.5, "pass": False},
        },
    }
    text = binding_tolerance(man)
    assert "joints_bearing (0.362 < 0.5)" in text
    assert "facing_deviation_rad (0.04 > 0.035)" in text and text.endswith("joints_overlap")


def test_search_curves_of_several_paths_join_only_the_answers_path(c2_48_package, tmp_path):
    """Records of a search with several paths are told apart by their notes ("path N:
    ..." from the second on); the curves' line joins the feasible k of the answer's path
    only, and a manifest with paths is drawn."""
    import copy

    from fabshell.io import report

    def rec(k, feasible, v, note):
        return {"k": k, "feasible": feasible, "metrics": {"congruence_error_mm": v}, "note": note}

    doc = {
        "search": [
            rec(12, True, 0.0, "symmetry orbits"),
            rec(10, True, 0.1, "round 1"),
            rec(9, False, 2.0, "final pass (2 nearest)"),
            rec(11, True, 0.2, "path 2: round 1"),
            rec(8, True, 0.3, "path 2: round 2"),
            rec(7, False, 3.0, "path 2: final pass (2 nearest)"),
            rec(9, True, 0.4, "path 3: round 1"),
        ],
        "k_search_paths": [
            {"path": p, "k": k, "best": p == 2} for p, k in ((1, 10), (2, 8), (3, 9))
        ],
    }
    assert [report._path(r) for r in doc["search"]] == [1, 1, 1, 2, 2, 2, 3]
    assert report._answer_line(doc, "congruence_error_mm") == [(8, 0.3), (11, 0.2)]
    doc["k_search_paths"] = None  # one path: every feasible record of the (only) path
    assert report._answer_line(doc, "congruence_error_mm") == [(10, 0.1), (12, 0.0)]
    # a real manifest relabelled as three paths, the answer from the first, is drawn
    code, out, man = c2_48_package
    many = copy.deepcopy(man)
    for i, r in enumerate(many["search"]):
        if i >= len(many["search"]) // 2:
            r["note"] = f"path 3: {r['note']}"
    many["k_search_paths"] = [{"path": p, "k": man["k"], "best": p == 1} for p in (1, 2, 3)]
    report.plot_search_curves(many, tmp_path / "curves.png")
    assert _read_png(tmp_path / "curves.png").shape[:2] == IMAGES["search_curves.png"]
