"""The report's events and summary page (lpre_plant.evaluation.plots, report): every plot
marks the events inside its span as vertical lines, the summary page carries the four
plots, the KPI table and every event, and kpis.json lists the events."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kpi_signals import commanded_run, toy_scaling
from lpre_plant.evaluation.events import Event
from lpre_plant.evaluation.plots import PLOT_NAMES, report_figures
from lpre_plant.evaluation.report import kpi_rows, report_from_arrays
from lpre_plant.evaluation.scoring import score_run

EVENTS = (Event(0.4, "CC igniter"), Event(1.6, "hand-over"), Event(2.2, "fault: VCH stuck"))


@pytest.fixture(scope="module")
def figures():
    run, scaling = commanded_run(), toy_scaling()
    scored = score_run(run.t_x_s, run.x, run.t_u_s, run.u, run.setpoint, scaling,
                       check_rates=False)
    a = scored.aligned
    figs = report_figures(scored.kpis, a.t_s, a.x, a.u, scaling, scored.limits, run, EVENTS,
                          kpi_rows(scored.kpis))
    return figs, a.t_s, scored.kpis


def _event_lines(ax) -> list[float]:
    return sorted(float(line.get_xdata()[0]) for line in ax.get_lines()
                  if line.get_color() == "m" and line.get_linestyle() == "-.")


def test_every_plot_marks_the_events_inside_its_span_on_every_axes(figures):
    figs, t, _ = figures
    assert list(figs) == list(PLOT_NAMES)
    assert t[0] > 0.4  # the ignition is before the analysed window: listed, not drawn
    for name, fig in figs.items():
        axes = [ax for ax in fig.get_axes() if ax.get_lines()]
        assert axes, name
        for ax in axes:
            assert _event_lines(ax) == [1.6, 2.2], name
        labels = [text.get_text().strip() for text in axes[0].texts]
        assert labels == ["hand-over", "fault: VCH stuck"], name


def test_the_summary_page_has_the_four_plots_the_kpi_table_and_every_event(figures):
    figs, _, kpis = figures
    summary = figs["summary"]
    plots = [ax for ax in summary.get_axes() if ax.get_lines()]
    assert [ax.get_ylabel() for ax in plots] == [
        "p_CC [-]", "MR / MR_r - 1 [%]", "speed [-]", "u / u_max [-]"]
    text = "\n".join(t.get_text() for ax in summary.get_axes() for t in ax.texts)
    for name, _, value in kpi_rows(kpis):
        assert f"{name}: {value}" in text
    for event in EVENTS:
        assert f"{event.t_s:.3f} s  {event.label}" in text
    # the p_CC panel draws the same trajectory as p_cc.png
    np.testing.assert_array_equal(plots[0].get_lines()[0].get_ydata(),
                                  figs["p_cc"].get_axes()[0].get_lines()[0].get_ydata())


def test_the_report_writes_the_summary_and_lists_the_events_in_kpis_json(tmp_path):
    out = tmp_path / "run"
    report = report_from_arrays(commanded_run(), toy_scaling(), out_dir=out, check_rates=False,
                                events=[(2.2, "fault: VCH stuck"), (1.6, "hand-over")])
    assert (out / "summary.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert report.events == (Event(1.6, "hand-over"), Event(2.2, "fault: VCH stuck"))
    doc = json.loads((out / "kpis.json").read_text())
    assert doc["events"] == [{"t_s": 1.6, "label": "hand-over"},
                             {"t_s": 2.2, "label": "fault: VCH stuck"}]


def test_a_run_without_events_keeps_its_kpis_json_as_before(tmp_path):
    report_from_arrays(commanded_run(), toy_scaling(), out_dir=tmp_path, check_rates=False)
    assert "events" not in json.loads((tmp_path / "kpis.json").read_text())
