import math
import os

import numpy as np

from chemcompact.plots import plot_pack_stress, plot_runlog, plot_stages
from chemcompact.results import RUNLOG_COLUMNS, Table, read_csv, stage_columns


def test_table_appends_atomically_and_reads_back(tmp_path):
    t = Table(tmp_path / "stages.csv", stage_columns(2))
    t.append({"stage": 0, "time_s": 0.0, "porosity": 0.2, "k_stokes_x_m2": 1e-12})
    t.append({"stage": 1, "time_s": 10.0, "porosity": 0.19})
    rows = read_csv(tmp_path / "stages.csv")
    assert [r["stage"] for r in rows] == [0, 1]
    assert rows[0]["k_stokes_x_m2"] == 1e-12 and math.isnan(rows[1]["k_stokes_x_m2"])
    again = Table(tmp_path / "stages.csv", stage_columns(2))
    assert len(again.rows) == 2  # reopening keeps what was written
    again.truncate(1)
    assert len(read_csv(tmp_path / "stages.csv")) == 1
    assert not list(tmp_path.glob(".*"))  # no temp files left behind
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "stages.csv").stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's 0600


def test_plots_write_png_files(tmp_path):
    t = np.logspace(3, 9, 20)
    runlog = [{c: 0.0 for c in RUNLOG_COLUMNS} | {"time_s": x, "porosity": 0.2 - 0.01 * i, "strain_vol": 0.01 * i,
                                                  "strain_axial": 0.01 * i, "strain_rate_vol_per_s": 1e-9 / (i + 1)}
              for i, x in enumerate(t)]
    stages = [{"stage": i, "time_s": x, "porosity": 0.2 - 0.02 * i, "k_stokes_x_m2": 1e-12 / (i + 1),
               "k_eq28_y_m2": 2e-12 / (i + 1), "k_avg_eq31_m2": 1.5e-12 / (i + 1)} for i, x in enumerate(t[:4])]
    paths = plot_runlog(runlog, tmp_path) + plot_stages(stages, tmp_path, dim=2)
    rng = np.random.default_rng(0)
    c = rng.random((30, 2))
    paths.append(plot_pack_stress(c, np.full(30, 0.08), [[0, 1], [2, 3]], [1e8, 2e8], tmp_path / "pack.png"))
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _capture(monkeypatch):
    """Keep every figure the plot functions save (to inspect what a reader sees)."""
    from chemcompact import plots

    figs = []
    real = plots._save

    def keep(fig, path, extra=()):
        figs.append(fig)
        return real(fig, path, extra)

    monkeypatch.setattr(plots, "_save", keep)
    return figs


def test_permeability_legends_say_colour_is_method_and_line_style_is_axis(tmp_path, monkeypatch):
    from matplotlib.legend import Legend

    figs = _capture(monkeypatch)
    t = [0.0, 1e7, 1e8, 1e9]
    rows = [{"stage": i, "time_s": x, "porosity": 0.2 - 0.02 * i, "k_eq28_x_m2": 2e-12 / (i + 1),
             "k_eq28_y_m2": 1e-12 / (i + 1), "k_hr_x_m2": 3e-12 / (i + 1), "k_hr_y_m2": 2.5e-12 / (i + 1),
             "k_avg_eq31_m2": 1.5e-12 / (i + 1)} for i, x in enumerate(t)]
    skipped = []
    plot_stages(rows, tmp_path, dim=2, t_arrest=5e8, skipped=skipped)
    assert any("Stokes" in s and "no Stokes values" in s for s in skipped)     # said, not silently left out
    assert any("stage 0 (t = 0)" in s for s in skipped)
    ax = figs[0].axes[0]
    legends = [c for c in ax.get_children() if isinstance(c, Legend)]
    assert len(legends) == 2
    by_title = {lg.get_title().get_text(): lg for lg in legends}
    methods, axes = by_title["method (colour)"], by_title["flow axis (line)"]
    assert [x.get_text() for x in methods.get_texts()][:2] == ["network (Eq. 28)", "network (hydraulic radius)"]
    assert any("arrest (15.8 years)" == x.get_text() for x in methods.get_texts())
    colours = [h.get_color() for h in methods.legend_handles[:2]]
    assert colours[0] != colours[1]
    styles = [h.get_linestyle() for h in axes.legend_handles]
    assert [x.get_text() for x in axes.get_texts()] == ["x", "y (loading)"] and styles[0] != styles[1]
    assert len({h.get_color() for h in axes.legend_handles}) == 1                # axis legend: style only
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    renderer = FigureCanvasAgg(figs[0]).get_renderer()
    assert methods.get_window_extent(renderer).x0 > ax.get_window_extent(renderer).x1   # outside: covers no curve


def test_pack_pictures_use_mm_one_stress_scale_and_label_3d_sections(tmp_path, monkeypatch):
    from matplotlib.collections import LineCollection

    figs = _capture(monkeypatch)
    rng = np.random.default_rng(1)
    c2 = rng.random((20, 2)) * 1e-3
    plot_pack_stress(c2, np.full(20, 1e-4), [[0, 1], [2, 3]], [1e8, 2e8], tmp_path / "a.png", vmax=4e8)
    c3 = rng.random((40, 3)) * 1e-3
    plot_pack_stress(c3, np.full(40, 2e-4), [[0, 1]], [5e7], tmp_path / "b.png", [0, 0, 0], [1e-3, 1e-3, 1e-3], vmax=4e8)
    for fig in figs:
        ax = fig.axes[0]
        assert "[mm]" in ax.get_xlabel() and "loading axis) [mm]" in ax.get_ylabel()
        assert ax.get_xlim()[1] <= 1.5                                           # mm, not m
        lcs = [c for c in ax.get_children() if isinstance(c, LineCollection)]
        if lcs:
            assert lcs[0].norm.vmax == 400.0                                     # MPa, the shared top
    assert "mid-section y = 0.5 mm" in figs[1].axes[0].get_title()
    assert "z (loading axis)" in figs[1].axes[0].get_ylabel()


def test_arrest_is_marked_on_the_time_plots(tmp_path, monkeypatch):
    figs = _capture(monkeypatch)
    t = np.logspace(3, 9, 10)
    runlog = [{c: 0.0 for c in RUNLOG_COLUMNS} | {"time_s": x, "porosity": 0.2 - 0.01 * i, "strain_vol": 0.01 * i,
                                                  "strain_axial": 0.01 * i, "strain_rate_vol_per_s": 1e-9}
              for i, x in enumerate(t)]
    plot_runlog(runlog, tmp_path, t_arrest=1e9)
    for fig in figs[:2]:
        labels = [line.get_label() for line in fig.axes[0].get_lines()]
        assert "arrest (31.7 years)" in labels


def test_a_window_stokes_k_is_plotted_at_the_window_porosity_beside_the_window_network(tmp_path, monkeypatch):
    """3-D rows with a Stokes window: Stokes and k_cal_window_* at stokes_window_porosity, the other
    networks at the whole sample's porosity, and the legend says which is which."""
    from matplotlib.legend import Legend

    figs = _capture(monkeypatch)
    rows = [{"stage": i, "time_s": 1e7 * (i + 1), "porosity": 0.3 - 0.02 * i, "stokes_window": 1,
             "stokes_window_porosity": 0.4 - 0.02 * i,
             **{f"k_{m}_{a}_m2": 1e-11 / (i + 1) for m in ("cal", "stokes", "cal_window") for a in "xyz"}}
            for i in range(3)]
    plot_stages(rows, tmp_path, dim=3)
    ax = figs[1].axes[0]                                             # permeability_vs_porosity.png
    colour = {}
    for line in ax.get_lines():
        colour.setdefault(line.get_color(), set()).update(np.round(line.get_xdata(), 9))
    assert colour["C2"] == colour["C4"] == {0.4, 0.38, 0.36}         # Stokes, window network: window porosity
    assert colour["C3"] == {0.3, 0.28, 0.26}                         # whole-sample network
    texts = [x.get_text() for lg in ax.get_children() if isinstance(lg, Legend) for x in lg.get_texts()]
    assert {"Stokes, window", "network (Stokes-calibrated), window",
            "network (Stokes-calibrated), whole sample"} <= set(texts)


def _snapshot(shape, grain_radius, n=60, seed=0):
    from porescale.snapshot import Snapshot

    rng = np.random.default_rng(seed)
    lo, hi = np.zeros(3), np.array([1.0, 1.0, 2.0])
    x = lo + rng.random((n, 3)) * (hi - lo)
    kw = dict(shape="cylinder", cylinder_radius=0.5) if shape == "cylinder" else {}
    return Snapshot(x, np.full(n, grain_radius), lo, hi, loading_axis=2, **kw)


def test_flags_are_codes_with_their_reasons_in_words_and_each_code_is_documented():
    """porescale.stage.stage_flags gives each code that applies with its reason in words (box: none;
    cylinder: a free-slip mantle, a radius < 5 median grain radii: 10 and 4 here), every code is one
    of FLAGS, and docs/config.md lists every code."""
    from pathlib import Path

    from porescale.stage import FLAGS, StageSettings, stage_flags

    mantle, thin = "free-slip cylinder mantle not validated", "cylinder radius 4 median grain radii < 5 not validated"
    cases = {("box", 0.05, "free-slip"): {}, ("box", 0.125, "no-slip"): {},
             ("cylinder", 0.05, "no-slip"): {}, ("cylinder", 0.05, "free-slip"): {"free_slip_mantle": mantle},
             ("cylinder", 0.125, "no-slip"): {"thin_cylinder": thin},
             ("cylinder", 0.125, "free-slip"): {"free_slip_mantle": mantle, "thin_cylinder": thin}}
    for (shape, r, side), flags in cases.items():
        got = stage_flags(_snapshot(shape, r), StageSettings(side_bc=side))
        assert list(got.items()) == list(flags.items()), (shape, r, side, got)     # in FLAGS order
    assert set(FLAGS) == {"free_slip_mantle", "thin_cylinder"} and all(FLAGS.values())
    docs = (Path(__file__).resolve().parents[1] / "docs" / "config.md").read_text()
    for code in FLAGS:
        assert f"`{code}`" in docs, code


def test_stage_rows_of_the_library_and_the_pipeline_hold_the_codes_and_their_messages_the_words():
    """Network-only rows of a free-slip cylinder: porescale.stage.stage_permeability (a library caller)
    and chemcompact.pipeline.stage_row (the permeability command's and the pipeline's path) give the
    same ";"-separated codes in ``flags`` and the reasons in words as the first message."""
    from chemcompact.pipeline import stage_row
    from porescale.stage import StageSettings, stage_permeability

    thin = stage_permeability(_snapshot("cylinder", 0.125, n=40), StageSettings(side_bc="free-slip", stokes=False))
    assert thin.row["flags"] == "free_slip_mantle;thin_cylinder"
    assert thin.messages[0] == ("outside the validated range: free-slip cylinder mantle not validated; "
                                "cylinder radius 4 median grain radii < 5 not validated")
    sp = stage_row(_snapshot("cylinder", 0.05, n=40), StageSettings(side_bc="free-slip"), stokes=False,
                   log=lambda *a: None)
    assert sp.row["flags"] == "free_slip_mantle"
    assert sp.messages[0] == "outside the validated range: free-slip cylinder mantle not validated"
    box = stage_row(_snapshot("box", 0.05, n=40), StageSettings(side_bc="free-slip"), stokes=False,
                    log=lambda *a: None)
    assert box.row["flags"] == "" and not any("validated" in m for m in box.messages)


def test_an_old_results_csv_without_the_window_columns_keeps_every_window_stokes_point(tmp_path, monkeypatch):
    """A 3-D results.csv written before stokes_window_porosity, k_cal_window_*, flags, k_stokes_err_*
    and stokes_levels: every stage's window Stokes k is still drawn (at the whole sample's porosity,
    said in the skipped list), on both plots."""
    figs = _capture(monkeypatch)
    new = set(stage_columns(3))
    old_cols = [c for c in stage_columns(3) if c not in {"stokes_window_porosity", "flags", "stokes_levels"}
                and not c.startswith(("k_cal_window_", "k_stokes_err_"))]
    assert len(old_cols) < len(new)
    t = Table(tmp_path / "results.csv", old_cols)
    for i in range(3):
        t.append({"stage": i, "time_s": 1e7 * (i + 1), "porosity": 0.3 - 0.02 * i, "stokes_window": 1,
                  "stokes_window_grains": 500,
                  **{f"k_{m}_{a}_m2": 1e-11 / (i + 1) for m in ("cal", "stokes") for a in "xyz"}})
    rows = read_csv(tmp_path / "results.csv")
    assert "stokes_window_porosity" not in rows[0]
    skipped = []
    plot_stages(rows, tmp_path / "plots", dim=3, skipped=skipped)
    from chemcompact.config import SECONDS_PER_YEAR

    for fig, xs in zip(figs, ([1e7 * (i + 1) / SECONDS_PER_YEAR for i in range(3)], [0.3, 0.28, 0.26])):
        stokes = [line for line in fig.axes[0].get_lines() if line.get_color() == "C2"]
        assert len(stokes) == 3                                          # x, y, z
        for line in stokes:
            np.testing.assert_allclose(line.get_xdata(), xs, rtol=1e-9)
            assert len(line.get_ydata()) == 3
    assert any("window porosity of stage 0, 1, 2" in s and "whole sample's porosity" in s for s in skipped), skipped
