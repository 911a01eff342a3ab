"""``rovlib identify``: fit your vehicle's plant model (surge, yaw, heave) to logged flights."""

from __future__ import annotations

import argparse

from rovlib.core.errors import RovlibError


def add_parser(commands) -> None:
    identify = commands.add_parser(
        "identify", help="fit your vehicle's plant model (surge, yaw, heave) to logged flights",
        description="Fit inertia, linear and quadratic damping and a steady force per axis "
                    "(surge from vision, yaw from the compass, heave from the depth sensor, "
                    "against the loop's logged demands) to one or more run logs by output error, "
                    "print each term with its standard deviation and the residual, and write the "
                    "model file a controller is given (rovlib.control.vehicle_model). Fly the "
                    "identification scenario to make the logs (rovlib live --scenario "
                    "identification). Refuses, naming the axis and what to fly, a log that does "
                    "not excite a mode.")
    identify.add_argument("--log", required=True, action="append", metavar="CSV",
                          help="run log of a flight (rovlib live --log; repeatable)")
    identify.add_argument("--out", required=True, metavar="YAML", help="model file to write")
    identify.add_argument("--thrusters", metavar="NAME",
                          help="the thrusters' layout, mixed by the loop, whose datasheet gives "
                               "the thrust at full demand: videoray or bluerov2 (default: unknown, "
                               "every term per unit of demand, as when an autopilot such as "
                               "ArduSub mixes its own thrusters)")
    identify.add_argument("--thruster-lag", type=float, metavar="S",
                          help="the propellers' time constant, s (default: the layout's; 0 "
                               "without --thrusters)")
    identify.add_argument("--name", help="the vehicle's name in the file (default: the file's)")
    identify.set_defaults(run=_run_identify)


def _run_identify(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rovlib.control import identification, vehicle_model
    from rovlib.core.tables import check_output_path

    out = Path(args.out)
    if out.suffix.lower() not in (".yaml", ".yml"):  # before the fit, which takes a while
        raise RovlibError(f"vehicle model file {out} must end in .yaml or .yml")
    check_output_path(out, out.suffix.lower(), "vehicle model file")
    result = identification.identify(args.log, args.thrusters, args.name or out.stem,
                                      lag_s=args.thruster_lag)
    vehicle_model.save(result.model, out)  # before the lines: see the module docstring
    for line in identification.describe(result):
        print(line)
    print(f"wrote {out}")
    return 0

