#!/usr/bin/env python3
"""KPIs and plots of one recorded run: scripts/report.py RUN.mcap [--out DIR].

Reads /lpre/state_true (the plant's true state x; /lpre/state when the recording
has no state_true), /lpre/valve_sections_cmd or else /lpre/valve_angles
(u; angles are turned into sections) and /lpre/reference (the one the controller's
last step used gives p_CC_r = x_r[2] and the reference mixture ratios of the x_r
flows; a recording without it falls back to /lpre/setpoint), computes the KPIs of
lpre_plant.evaluation.kpis (the sectional velocity limits included unless --no-rates),
writes DIR/kpis.json and four PNG plots (p_cc, mixture_ratios,
speeds, sections, summary) and prints the KPI table; a run whose reference moves
(throttling) is also scored per plateau of constant reference ("plateaus" in
kpis.json, a second table). Messages the nodes would drop
are skipped and counted (one line on stderr, and "skipped_messages" in
kpis.json). Exit status 0, or 2 (one line on stderr) for a missing file, a
missing topic, unusable data, or a truncated or damaged file without
--allow-truncated (which then reads every readable record).

The work is `lpre_plant.evaluation.report.report_recording` (--allow-truncated
reads a recording whose writer was killed). States are non-dimensional by the
nominal engine's equilibrium (`engine_scaling(build_engine())`).
"""

from __future__ import annotations

import json
import pathlib
import sys
import warnings
from collections.abc import Sequence

from lpre_plant.cli import arg_types
from lpre_plant.evaluation.kpis import KpiWindow
from lpre_plant.evaluation.recorded_run import U_SOURCES, describe_skipped
from lpre_plant.evaluation.report import format_plateau_table, format_table, report_recording
from lpre_plant.recording.scan import TruncatedRecordingWarning


def main(argv: Sequence[str] | None = None) -> int:
    ap = arg_types.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", type=pathlib.Path, help="RUN.mcap")
    ap.add_argument("--out", type=pathlib.Path, default=None,
                    help="folder for kpis.json and the plots (default: the recording's)")
    ap.add_argument("--u-source", choices=U_SOURCES, default="auto",
                    help="valve sections from the commands or the actual angles")
    ap.add_argument("--t-start", type=arg_types.finite_float, default=KpiWindow().t_start_s,
                    help="start of the analysed window [s]")
    ap.add_argument("--final-window", type=arg_types.positive_float,
                    default=KpiWindow().final_window_s,
                    help="length of the static-error window [s]")
    ap.add_argument("--no-rates", dest="check_rates", action="store_false",
                    help="leave the sectional velocity limits out of the constraint check")
    ap.add_argument("--allow-truncated", action="store_true",
                    help="read a recording whose writer was killed (no MCAP footer)")
    ap.add_argument("--faults", type=pathlib.Path, default=None, metavar="FAULTS.json",
                    help="the run's faults (Faults.to_mapping, as sil.py writes DIR/faults.json):"
                         " their onsets are marked on the plots")
    args = ap.parse_args(argv)
    if not args.recording.exists():
        print(f"report.py: no such recording: {args.recording}", file=sys.stderr)
        return 2
    out = args.recording.parent if args.out is None else args.out

    from lpre_plant.model.nlss import engine_scaling
    from lpre_plant.model.parameters import build_engine

    scaling = engine_scaling(build_engine())
    events: tuple[tuple[float, str], ...] = ()
    if args.faults is not None:
        from lpre_plant.model.faults import Faults

        try:
            events = Faults.from_mapping(json.loads(args.faults.read_text())).events()
        except (OSError, ValueError) as err:  # ModelError is a ValueError
            print(f"report.py: --faults {args.faults}: {err}", file=sys.stderr)
            return 2
    try:
        window = KpiWindow(t_start_s=args.t_start, final_window_s=args.final_window)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", TruncatedRecordingWarning)
            report = report_recording(args.recording, scaling, out, u_source=args.u_source,
                                      window=window, check_rates=args.check_rates,
                                      allow_truncated=args.allow_truncated, events=events)
        for warning in caught:
            print(f"report.py: warning: {warning.message}", file=sys.stderr)
    except ImportError as err:
        print(f"report.py: cannot read MCAP recordings here: {err}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError, OSError) as err:  # KpiError, RecordingError, ...
        print(f"report.py: {args.recording}: {err}", file=sys.stderr)
        return 2
    kpis_json = json.loads(report.files[0].read_text()) if report.files else {}
    skipped = kpis_json.get("source", {}).get("skipped_messages")
    if skipped:
        print(f"report.py: skipped messages the nodes would drop: {describe_skipped(skipped)}",
              file=sys.stderr)
    print(format_table(report.kpis))
    if report.plateau_scores is not None:
        scores = report.plateau_scores
        print(f"\n{len(scores.plateaus)} plateau(s) among {len(scores.segments)} reference "
              f"segments (a plateau: at least {scores.min_length_s:g} s of one reference; "
              f"the table above is against the last):")
        print(format_plateau_table(scores.plateaus))
    print(f"wrote {', '.join(str(p) for p in report.files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
