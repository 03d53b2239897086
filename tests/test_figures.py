"""The figures: legends inside the canvas in even rows, Fig. 8's intervals on a log axis."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PD, SHORT, Unstable
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.container import BarContainer

from evaluate.reporting import figures
from evaluate.reporting.summary import summarize
from evaluate.running.episode import EpisodeResult, run_episode
from evaluate.scoring.metrics import EpisodeMetrics
from puma_env.env import PumaFaultyEnv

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


def _error_bars(ax) -> list[tuple[np.ndarray, np.ndarray]]:
    """(low, high) ends of every bar container's error bars."""
    ends = []
    for container in (c for c in ax.containers if isinstance(c, BarContainer)):
        segments = container.errorbar.lines[2][0].get_segments()
        ends.append((np.array([s[0][1] for s in segments]), np.array([s[1][1] for s in segments])))
    return ends


def test_monte_carlo_error_bars_are_the_tables_intervals_and_stay_on_the_log_axis(skewed_study):
    _, summaries, values = skewed_study
    assert summaries[0].cells["iae"][0].std > summaries[0].cells["iae"][0].mean
    fig = figures.indices_figure(summaries, ("iae",))
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    ends = _error_bars(ax)
    assert len(ends) == len(values)
    for (low, high), s in zip(ends, summaries):
        np.testing.assert_allclose(low, [c.ci_low for c in s.cells["iae"]])
        np.testing.assert_allclose(high, [c.ci_high for c in s.cells["iae"]])
        assert np.all(low > 0.0)
    assert "95 % bootstrap interval of the mean" in fig._suptitle.get_text()


def test_a_bar_without_an_interval_or_of_a_single_episode_has_no_error_bar(skewed_study):
    results, _, _ = skewed_study
    diverged = [EpisodeResult("sac", i, "diverged" if i else "ok", r.metrics, 1.0)
                for i, r in enumerate(results[:3])]  # one completed episode: no interval
    summaries = summarize([*results, *diverged], ["ctc", "pid", "sac"])
    assert summaries[2].cells["iae"][0].ci_low is None
    bars = [c for c in figures.indices_figure(summaries, ("iae",)).axes[0].containers
            if isinstance(c, BarContainer)]
    assert [container.errorbar is None for container in bars] == [False, False, True]
    single = summarize(results[:1] + results[3:4], ["ctc", "pid"])
    bars = [c for c in figures.indices_figure(single, ("iae",)).axes[0].containers
            if isinstance(c, BarContainer)]
    assert len(bars) == 2 and all(container.errorbar is None for container in bars)


def test_figure_writers_name_every_figure_or_only_fig8(trajectories, skewed_study, tmp_path):
    _, summaries, _ = skewed_study
    assert tuple(figures.figure_writers(trajectories, summaries)) == figures.FIGURE_FILES
    assert tuple(figures.figure_writers({}, summaries)) == ("fig8_indices.png",)
    paths = figures.save_figures(tmp_path, {}, summaries, ("iae",))
    assert paths == [tmp_path / "fig8_indices.png"] and paths[0].stat().st_size > 0


def test_one_row_when_the_legend_fits(trajectories):
    fig = figures.error_figure({name: trajectories[name] for name in NAMES[:3]})
    assert math.ceil(len(fig.legends[0].get_texts()) / fig.legends[0]._ncols) == 1
