"""The figures: what a reader would notice and a machine can measure (legends and text inside
the canvas, the reference beneath the controllers, symmetric log errors, saturation lines, no bars
on log axes, N in the titles, robust limits of the study figures), and on the figures of the
shipped controllers no legend over data, no text beyond the canvas, no line hidden under
another."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PD, SHORT, Unstable
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import ErrorbarContainer

import puma_env
from evaluate.reporting import figures
from evaluate.reporting.learning import curves_figure
from evaluate.reporting.summary import summarize
from evaluate.running.episode import EpisodeResult, run_episode
from evaluate.scoring.metrics import EpisodeMetrics
from puma_env import PumaFaultyEnv

#: Every registered controller and a user's one: the longest legends the figures get.
NAMES = ("ctc", "pid", "pid_smc", "nftsmc", "aft2ftsmc", "sac", "my-own-controller")


@pytest.fixture(scope="module")
def trajectories():
    runs = {name: run_episode(PumaFaultyEnv(SHORT), PD(), name=name) for name in NAMES[:-1]}
    runs[NAMES[-1]] = run_episode(PumaFaultyEnv(SHORT), Unstable(), name=NAMES[-1])
    return runs


def _rows(n_entries: int, ncols: int) -> list[int]:
    """Entries per row of a matplotlib legend, which fills its columns as evenly as it can."""
    per_column = [n_entries // ncols + (c < n_entries % ncols) for c in range(ncols)]
    return [sum(height > row for height in per_column) for row in range(max(per_column))]


@pytest.mark.parametrize("draw", [figures.tracking_figure, figures.error_figure,
                                  figures.control_figure, figures.wrist_path_figure])
@pytest.mark.parametrize("count", [3, len(NAMES)])
def test_legends_fit_the_canvas_in_even_rows(trajectories, draw, count):
    fig = draw({name: trajectories[name] for name in NAMES[:count]})
    FigureCanvasAgg(fig).draw()
    (legend,) = fig.legends
    box = legend.get_window_extent(fig.canvas.get_renderer())
    assert 0.0 <= box.x0 and box.x1 <= fig.bbox.width and 0.0 <= box.y0
    rows = _rows(len(legend.get_texts()), legend._ncols)
    assert len(rows) == 1 or min(rows) > max(rows) / 2, rows


def _metrics(iae: tuple[float, float, float]) -> EpisodeMetrics:
    return EpisodeMetrics(iae=iae, ise=iae, iate=iae, isv=iae, rms=iae, peak=iae,
                          chattering=iae, faults=(), t_start=0.0, t_end=1.0,
                          settle_threshold=1e-2)


@pytest.fixture
def skewed_study():
    """Three episodes per controller whose standard deviation exceeds the mean."""
    values = {"ctc": (1e-4, 2e-4, 1.0), "pid": (1e-3, 1e-3, 5.0)}
    results = [EpisodeResult(controller=name, episode=i, status="ok",
                             metrics=_metrics((v, 1e3 * v, v)), end_time=1.0)
               for name, vs in values.items() for i, v in enumerate(vs)]
    return results, summarize(results, list(values)), values


def _error_bars(ax) -> list[tuple[float, float] | None]:
    """(low, high) of every dot's error bar, None for a dot without one, in drawing order."""
    ends = []
    for container in (c for c in ax.containers if isinstance(c, ErrorbarContainer)):
        if not container.has_yerr:
            ends.append(None)
            continue
        (segment,) = container.lines[2][0].get_segments()
        ends.append((segment[0][1], segment[1][1]))
    return ends


def test_monte_carlo_error_bars_are_the_tables_intervals_and_stay_on_the_log_axis(skewed_study):
    _, summaries, values = skewed_study
    assert summaries[0].cells["iae"][0].std > summaries[0].cells["iae"][0].mean
    fig = figures.indices_figure(summaries, ("iae",))
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    ends = _error_bars(ax)
    expected = [(c.ci_low, c.ci_high) for s in summaries for c in s.cells["iae"]]
    assert len(ends) == len(expected) == 3 * len(values)
    np.testing.assert_allclose(ends, expected)
    assert all(low > 0.0 for low, _ in ends)
    assert "95 % bootstrap interval" in fig._suptitle.get_text()


def test_a_dot_without_an_interval_or_of_a_single_episode_has_no_error_bar(skewed_study):
    results, _, _ = skewed_study
    diverged = [EpisodeResult("sac", i, "diverged" if i else "ok", r.metrics, 1.0)
                for i, r in enumerate(results[:3])]  # one completed episode: no interval
    summaries = summarize([*results, *diverged], ["ctc", "pid", "sac"])
    assert summaries[2].cells["iae"][0].ci_low is None
    ends = _error_bars(figures.indices_figure(summaries, ("iae",)).axes[0])
    assert [end is None for end in ends] == [False] * 6 + [True] * 3
    single = summarize(results[:1] + results[3:4], ["ctc", "pid"])
    assert _error_bars(figures.indices_figure(single, ("iae",)).axes[0]) == [None] * 6


@pytest.mark.parametrize("study", ["one episode", "monte carlo"])
def test_fig8_has_no_bars_logs_the_tracking_indices_and_gives_n(skewed_study, study):
    results, summaries, _ = skewed_study
    if study == "one episode":
        summaries = summarize(results[:1] + results[3:4], ["ctc", "pid"])
    fig = figures.indices_figure(summaries, ("iae", "ise", "isv"))
    assert not [p for ax in fig.axes for p in ax.patches]  # no bar, on any axis
    assert [ax.get_yscale() for ax in fig.axes[:3]] == ["log", "log", "linear"]
    title = fig._suptitle.get_text()
    assert ("N = 3 episodes" in title) if study == "monte carlo" else ("one episode" in title)
    if study == "monte carlo":  # the mean ranks the table bolds, on the scale 1..controllers
        ranks = fig.axes[3]
        assert ranks.get_ylim() == (0.5, len(summaries) + 0.5)
        dots = [c.lines[0].get_ydata()[0] for c in ranks.containers]
        assert dots == [c.episode_rank for s in summaries for c in s.cells["iae"]]


def test_isv_is_shown_in_per_cent_of_the_best(skewed_study):
    results, _, _ = skewed_study
    summaries = summarize(results[:1] + results[3:4], ["ctc", "pid"])
    ax = figures.indices_figure(summaries, ("isv",)).axes[0]
    dots = [c.lines[0].get_ydata()[0] for c in ax.containers]
    isv = [c.mean for s in summaries for c in s.cells["isv"]]
    best = [min(isv[j], isv[3 + j]) for j in range(3)]
    np.testing.assert_allclose(dots, [100.0 * (v / best[k % 3] - 1.0) for k, v in enumerate(isv)])


def test_figure_writers_name_every_figure_or_only_fig8(trajectories, skewed_study, tmp_path):
    _, summaries, _ = skewed_study
    assert tuple(figures.figure_writers(trajectories, summaries)) == figures.FIGURE_FILES
    assert tuple(figures.figure_writers({}, summaries)) == ("fig8_indices.png",)
    paths = figures.save_figures(tmp_path, {}, summaries, ("iae",))
    assert paths == [tmp_path / "fig8_indices.png"] and paths[0].stat().st_size > 0


def test_one_row_when_the_legend_fits(trajectories):
    fig = figures.error_figure({name: trajectories[name] for name in NAMES[:3]})
    assert math.ceil(len(fig.legends[0].get_texts()) / fig.legends[0]._ncols) == 1


def test_the_reference_lies_beneath_and_the_onsets_name_their_joints(trajectories):
    fig = figures.tracking_figure({name: trajectories[name] for name in NAMES[:3]})
    for ax in fig.axes:
        reference, *runs = [line for line in ax.get_lines() if line.get_label() != "_nolegend_"
                            and not line.get_label().startswith("_child")][:4]
        assert reference.get_label() == "reference"
        assert all(run.get_zorder() > reference.get_zorder() for run in runs)
        assert len({tuple(run.get_dashes() if hasattr(run, "get_dashes") else ())
                    for run in runs}) >= 1
    assert [t.get_text() for t in fig.axes[0].texts] == ["j1"]  # SHORT: one fault, on joint 1


def test_errors_are_on_symmetric_log_axes(trajectories):
    fig = figures.error_figure({name: trajectories[name] for name in NAMES[:3]})
    assert [ax.get_yscale() for ax in fig.axes] == ["symlog"] * 3
    assert "$e = q_d - q$" in fig.axes[0].get_ylabel()


def test_torques_lie_between_the_scenarios_saturation_lines(trajectories):
    runs = {name: trajectories[name] for name in NAMES[:3]}
    fig = figures.control_figure(runs)
    limits = next(iter(runs.values())).scenario["torque_limit"]
    for ax, limit in zip(fig.axes, limits):
        levels = {line.get_ydata()[0] for line in ax.get_lines()
                  if line.get_linestyle() == "--" and len(set(line.get_ydata())) == 1}
        assert levels == {limit, -limit}
        assert ax.get_ylim() == pytest.approx((-1.08 * limit, 1.08 * limit))


def test_the_wrist_figure_shows_the_deviation_in_mm_and_distinct_end_markers(trajectories):
    fig = figures.wrist_path_figure({name: trajectories[name] for name in NAMES[:4]})
    deviation = next(ax for ax in fig.axes if ax.name == "rectilinear")
    assert deviation.get_yscale() == "log" and "(mm)" in deviation.get_ylabel()
    ends = [line.get_marker() for line in deviation.get_lines() if line.get_marker() != "None"]
    assert len(ends) == len(set(ends)) == 4


@pytest.mark.parametrize("draw", [figures.tracking_figure, figures.error_figure,
                                  figures.control_figure, figures.wrist_path_figure])
def test_no_text_leaves_the_canvas(trajectories, draw):
    fig = draw(trajectories)
    FigureCanvasAgg(fig).draw()
    assert not text_outside(fig)


def _study(controller: str, effort_outlier: float):
    """A two-objective Optuna study of 62 trials (a real one has 100): the defaults, a front,
    and one outlying trial."""
    optuna = pytest.importorskip("optuna")
    from optuna.distributions import FloatDistribution
    from optuna.trial import create_trial

    from evaluate.studies.tuning.space import default_point

    study = optuna.create_study(directions=["minimize", "minimize"])
    point = default_point(controller)
    distributions = {k: FloatDistribution(0.1, 10.0, log=True) for k in point}
    for k, (objective, effort) in enumerate([(0.1, 300.0), *((0.02 * 1.1 ** i, 900.0 / 1.1 ** i)
                                                             for i in range(60)),
                                             (1.0, effort_outlier)]):
        params = point if k == 0 else {name: 1.0 + k / 100 for name in point}
        study.add_trial(create_trial(params=params, distributions=distributions,
                                     values=[objective, effort], user_attrs={
                                         "objective": objective, "effort": effort,
                                         "nominal_error": 0.0}))
    return study


def test_the_pareto_axes_are_robust_to_an_outlier_marked_at_the_edge():
    from evaluate.studies.tuning.report import pareto_figure

    ax = pareto_figure({c: _study(c, 1e7) for c in ("pid", "ctc")}).axes[0]
    assert ax.get_ylim()[1] < 1e5  # not stretched to the outlier's 1e7
    at_edge = [line for line in ax.get_lines() if line.get_marker() == "^"]
    assert len(at_edge) == 2 and all(line.get_ydata()[0] == ax.get_ylim()[1] for line in at_edge)
    defaults = [line.get_marker() for line in ax.get_lines() if line.get_markersize() == 10]
    assert len(set(defaults)) == 2
    assert "per second (N m/s)" in ax.get_ylabel()


def test_the_learning_curves_axis_is_set_by_the_curves_not_by_a_far_reference():
    curve = [{"simulation_steps": 1000 * k, "wall_time_s": 60.0 * k, "iqm": 1.0 + 0.1 * k,
              "low": 0.9, "high": 1.5} for k in range(1, 5)]
    analysis = {"sac-ctc": {"curve": curve, "seeds": [0, 1],
                            "reference": {"controller": "ctc", "gains": "default"},
                            "reference_validation_score": 1e6}}
    fig = curves_figure(analysis)
    ax = fig.axes[0]
    assert ax.get_ylim()[1] < 10.0
    assert "(rad s)" in ax.get_ylabel()
    assert any("above the axis" in t.get_text() for t in fig.axes[1].texts)


# What a reader notices, measured on the figures puma-eval draws for the shipped controllers
# (the paper's scenario cut to 3.5 s, every fault in it): a legend over data, text beyond the
# canvas, a line hidden under another.

#: A legend over more than this fraction of a line's drawn points hides data.
LEGEND_OVER = 0.1
#: A line whose drawn points lie under a later one for more than this fraction is hidden.
HIDDEN_OVER = 0.8
_MAX_POINTS = 400  # of a line, evenly picked, for the distances


def _drawn_points(line, ax) -> np.ndarray:
    """A line's points in display pixels, those inside its axes only (what is drawn)."""
    xy = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
    xy = xy[np.isfinite(xy).all(axis=1)]
    box = ax.bbox
    return xy[(xy[:, 0] >= box.x0) & (xy[:, 0] <= box.x1)
              & (xy[:, 1] >= box.y0) & (xy[:, 1] <= box.y1)]


def _pick(points: np.ndarray, count: int = _MAX_POINTS) -> np.ndarray:
    return points[np.linspace(0, len(points) - 1, min(count, len(points))).astype(int)]


def _data_lines(fig):
    """(axes, line) of every visible line with at least two points on a 2-D axes."""
    return [(ax, line) for ax in fig.axes if ax.name != "3d" for line in ax.get_lines()
            if line.get_visible() and len(line.get_xydata()) >= 2]


def legends_over_data(fig) -> list[str]:
    """Every (legend, line) where the legend's box holds more than :data:`LEGEND_OVER` of the
    line's drawn points."""
    renderer = fig.canvas.get_renderer()
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes if ax.get_legend())]
    found = []
    for legend in legends:
        box = legend.get_window_extent(renderer)
        for ax, line in _data_lines(fig):
            points = _drawn_points(line, ax)
            if len(points) == 0:
                continue
            inside = ((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
                      & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1)).mean()
            if inside > LEGEND_OVER:
                found.append(f"legend over {inside:.0%} of {line.get_label()!r}")
    return found


def _solid(line) -> bool:
    return line.get_linestyle() in ("-", "solid")


def hidden_lines(fig) -> list[str]:
    """Every line whose drawn path lies, for more than :data:`HIDDEN_OVER` of its points,
    under a line drawn after it (higher zorder, or the same and added later) that is solid and
    at least as wide: nothing of it shows there (no gap of a dash, no wider stroke)."""
    px = fig.dpi / 72.0
    found = []
    for ax in (a for a in fig.axes if a.name != "3d"):
        lines = [line for a, line in _data_lines(fig) if a is ax and line.get_linestyle() != "None"]
        order = sorted(range(len(lines)), key=lambda k: (lines[k].get_zorder(), k))
        for rank, k in enumerate(order):
            bottom = lines[k]
            under = _pick(_drawn_points(bottom, ax))
            if len(under) < 10:
                continue
            for top in (lines[j] for j in order[rank + 1:]):
                if not _solid(top) or top.get_linewidth() < bottom.get_linewidth():
                    continue
                over = _pick(_drawn_points(top, ax), 8 * _MAX_POINTS)
                if len(over) == 0:
                    continue
                reach = 0.5 * (top.get_linewidth() - bottom.get_linewidth()) * px + 0.5
                distance = np.sqrt(((under[:, None, :] - over[None, :, :]) ** 2).sum(-1)).min(1)
                covered = (distance <= reach).mean()
                if covered > HIDDEN_OVER:
                    found.append(f"{ax.get_ylabel() or ax.get_title()!r}: {bottom.get_label()!r} "
                                 f"{covered:.0%} under {top.get_label()!r}")
    return found


def text_outside(fig) -> list[str]:
    """The drawn extent of the figure (every artist's box), where it leaves the canvas."""
    drawn = fig.get_tightbbox(fig.canvas.get_renderer())  # in inches
    canvas = fig.bbox_inches
    return [] if (drawn.x0 >= canvas.x0 - 0.01 and drawn.y0 >= canvas.y0 - 0.01
                  and drawn.x1 <= canvas.x1 + 0.01 and drawn.y1 <= canvas.y1 + 0.01) else [
        f"drawn {drawn} beyond the canvas {canvas}"]


@pytest.fixture(scope="module")
def shipped_figures():
    """Fig. 3-8 of the default controllers and SAC on the paper's scenario cut to 3.5 s."""
    import agents  # noqa: F401  (registers the shipped controllers)
    from agents import make
    from evaluate.cli.eval_options import default_controllers
    from evaluate.running.episode import episode_metrics

    scenario = puma_env.paper().truncated(3.5)
    # the shipped default rows, whatever controllers other tests of this process registered
    shipped = {n for n, f in agents.registry._REGISTRY.items()
               if f.__module__.startswith("agents.")}
    names = [*(n for n in default_controllers() if n in shipped), "sac"]
    runs = {name: run_episode(PumaFaultyEnv(scenario), make(name), name=name) for name in names}
    results = [EpisodeResult(controller=name, episode=0, status="ok",
                             metrics=episode_metrics(run), end_time=3.5)
               for name, run in runs.items()]
    drawings = (figures.payload_figure, figures.tracking_figure, figures.error_figure,
                figures.control_figure, figures.wrist_path_figure)
    drawn = {name: draw(runs) for name, draw in zip(figures.FIGURE_FILES, drawings)}
    drawn[figures.FIGURE_FILES[5]] = figures.indices_figure(summarize(results, names))
    for fig in drawn.values():
        FigureCanvasAgg(fig).draw()
    return drawn


@pytest.mark.parametrize("check", [legends_over_data, hidden_lines, text_outside])
def test_what_a_reader_notices_on_the_figures_puma_eval_draws(shipped_figures, check):
    found = {name: check(fig) for name, fig in shipped_figures.items()}
    assert not {name: problems for name, problems in found.items() if problems}


def test_the_checks_see_a_hidden_line_and_a_legend_over_data():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3), dpi=100)
    ax = fig.add_subplot()
    t = np.linspace(0.0, 1.0, 200)
    ax.plot(t, t, label="under", linewidth=1.0, linestyle="--")
    ax.plot(t, t, label="over", linewidth=1.5)
    ax.plot(t, 1.0 - t, label="seen through the dashes", linewidth=1.0)
    ax.plot(t, 1.0 - t, label="dashed", linewidth=2.0, linestyle=(0, (4, 2)))
    ax.legend(loc="center", fontsize=14)
    FigureCanvasAgg(fig).draw()
    assert hidden_lines(fig) == ["'': 'under' 100% under 'over'"]
    assert legends_over_data(fig) and not text_outside(fig)


def test_fig5_has_one_linear_band_for_every_panel_stated_in_its_title(trajectories):
    fig = figures.error_figure({name: trajectories[name] for name in NAMES[:4]})
    bands = {ax.yaxis.get_transform().linthresh for ax in fig.axes}
    assert len(bands) == 1
    (band,) = bands
    assert f"10^{{{round(np.log10(band))}}}" in fig.get_suptitle()


def test_fig4_zooms_where_the_runs_lie_on_the_reference(shipped_figures):
    fig = shipped_figures[figures.FIGURE_FILES[1]]
    insets = [inset for ax in fig.axes for inset in ax.child_axes]
    assert insets
    for ax in fig.axes:
        for inset in ax.child_axes:
            low, high = inset.get_ylim()
            assert high - low <= 0.5 * abs(np.subtract(*ax.get_ylim()))  # a zoom
            assert len(inset.get_lines()) >= 3  # the reference and the runs


def test_fig7_log_axis_clips_no_curve(trajectories):
    fig = figures.wrist_path_figure({name: trajectories[name] for name in NAMES[:4]})
    deviation = next(ax for ax in fig.axes if ax.name == "rectilinear")
    low, high = deviation.get_ylim()
    for line in deviation.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)[1:]
        y = y[np.isfinite(y) & (y > 0.0)]
        if y.size:
            assert low <= y.min() and y.max() <= high, line.get_label()
