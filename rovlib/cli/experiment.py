"""``rovlib experiment``: rerun one of the paper's IAE tables (2-5) in the simulator."""

from __future__ import annotations

import argparse
import sys


def add_parser(commands) -> None:
    experiment = commands.add_parser(
        "experiment", help="rerun one of the paper's IAE tables (2-5) in the simulator",
        description="Fly each flight of the table in closed loop with the stereo-vision "
                    "measurements in the loop (rendered frames through the vision pipeline, "
                    "Kalman filters, fuzzy PD controllers), and write one CSV row per flight and "
                    "column (the constant rows of Tables 2-4 at a speed are one flight, Table 5's "
                    "three rows another): its heading, surge and distance IAE (mean over seeds, "
                    "standard deviation, 95 % half-width) beside the paper's where it scored "
                    "them. A plot of seed 0's runs is written beside the CSV (same name, .png). "
                    "With --seeds N > 1 every column but the reference (stereo-paper if flown, "
                    "else the first) is compared with it flight by flight: a paired t-test on log "
                    "IAE over the seeds, Holm-adjusted over each IAE's comparisons, and one "
                    "sentence per column and IAE says what that shows.")
    experiment.add_argument("--table", required=True, choices=("2", "3", "4", "5", "all"),
                            help="the paper's table: 2 heading, 3 surge, 4 distance, 5 combined, "
                                 "all (2-5, and Table 6's loop times)")
    experiment.add_argument("--out", required=True, metavar="CSV", help="results file (.csv)")
    experiment.add_argument("--seeds", type=int, default=1, help="seeded runs per row (default 1)")
    experiment.add_argument("--method", default="stereo-fast",
                            help="comparison column(s), comma-separated: stereo-paper (the "
                                 "paper's pipeline as it describes it), stereo-descriptor (the "
                                 "paper's method on the comparison methods' ORB front end), "
                                 "stereo-fast (rovlib's KLT front end; alias stereo), laser "
                                 "(mono + two laser dots, the paper's \"SLAM lasers\"), "
                                 "stereo-vo (keyframe PnP, rovlib's analogue of \"SLAM "
                                 "stereo\"), imu (mono + IMU scale filter, \"SLAM IMU\"), "
                                 "orbslam3-stereo (the real ORB-SLAM3 stereo, \"SLAM stereo\" "
                                 "itself, an external peer process: needs make peers), or all "
                                 "(the six rovlib columns, no peer; all,orbslam3-stereo adds "
                                 "it); default stereo-fast")
    experiment.add_argument("--flights", metavar="CSV",
                            help="one row per finished flight, appended as each ends; flights "
                                 "already in it, flown by the same code with the same settings, "
                                 "are not flown again (default: OUT_flights.csv beside --out); "
                                 "nor are flights in the result cache (rovlib cache info)")
    experiment.add_argument("--duration", type=float, metavar="S",
                            help="seconds per run (default: each scenario's own length)")
    experiment.add_argument("--jobs", type=int, default=1,
                            help="parallel processes through joblib (default 1; -1 all cores); "
                                 "with --scheduler local, the local cluster's workers")
    experiment.add_argument("--scheduler", metavar="ADDRESS|local",
                            help="run every flight as a task on a Dask cluster: local (a "
                                 "LocalCluster of --jobs worker processes on 127.0.0.1, closed "
                                 "at the end) or a running scheduler's address, e.g. "
                                 "tcp://HOST:8786 (its workers must run this rovlib)")
    experiment.add_argument("--controller", choices=("paper", "rovlib"), default="paper",
                            help="controller preset: the paper's three fuzzy PD controllers, or "
                                 "rovlib's (gyro-aided heading, fuzzy PD + I, ramped setpoints; "
                                 "rovlib.control.preset) (default %(default)s)")
    experiment.set_defaults(run=_run_experiment)


def _run_experiment(args: argparse.Namespace) -> int:
    from rovlib.core import tables
    from rovlib.live import loop_settings
    from rovlib.studies import cache, campaigns, comparison_columns, experiments, verdicts

    out = tables.check_csv_path(args.out)
    cache.folder()  # a ROVLIB_CACHE that cannot be one fails now, not after the flights
    numbers = list(experiments.TABLES) if args.table == "all" else [int(args.table)]
    methods = comparison_columns.parse_methods(args.method)
    flights_path = args.flights or out.with_name(out.stem + "_flights.csv")
    logs = {}
    settings = loop_settings.LoopSettings(controller=args.controller)
    rows, flights = campaigns.campaign(numbers, methods, args.seeds, args.duration,
                                         settings=settings, n_jobs=args.jobs, flights_path=flights_path, logs=logs,
                                         progress=sys.stderr.isatty(), scheduler=args.scheduler)
    tables.write_csv(experiments.flight_table(flights, methods, numbers), out,
                     experiments.TABLE_COLUMNS)
    print(verdicts.side_by_side(flights, methods, numbers))
    if args.seeds > 1 and len(methods) > 1:
        reference = verdicts.reference_of(methods)
        print()
        for quantity in experiments.QUANTITIES:
            family = verdicts.table_family(flights, quantity, reference, methods, numbers)
            for name in methods:
                if name != reference:
                    print(verdicts.sentence(family, name, quantity))
    if args.table == "all":
        print()
        print(experiments.table6_markdown(experiments.loop_times(flights, methods)))
    figure = out.with_suffix(".png")
    wanted = {(r["table"], r["method"], r["condition"]) for r in rows}
    if wanted <= set(logs):
        _plot_runs({key: logs[key] for key in wanted}, rows, figure)
        print(f"wrote {out}, {flights_path} (one row per flight) and {figure}")
    else:
        print(f"wrote {out} and {flights_path} (one row per flight); no plot: seed 0's flights "
              f"came from {flights_path}, which keeps their numbers, not their logs")
    return 0


def _plot_runs(logs, rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rovlib.core.plots import save_atomically
    from rovlib.studies import experiments

    fig = experiments.plot_runs(logs, rows)
    save_atomically(fig, path)
    plt.close(fig)

