"""``kw_estimate``: estimate the walker's parameters from a Vicon export, or write a synthetic one.

    kw_estimate estimate TRIAL.csv|TRIAL.c3d [--map MAP.yaml] [--method llse|bounded|weak] [--ms 0.1] [--b1 0.25]
                [--cutoff 10] [--margin 0.02] [--phases 0,1] [--slope SLOPE] [--compare PNG]
    kw_estimate synth OUT.csv [--rate 100] [--duration 3] [--noise 0] [--gap-rate 0] [--seed 0]

The trial's report (the gaps of each marker, frame numbers absent from the file, a dropped
truncated row) is printed before the estimate. A lab's own export needs its own skeleton map:
``kw_mocap_info TRIAL.csv --map-template MAP.yaml`` writes one to fill in. Exit status 0 on
success, 2 on bad input (the message names the file, line, column, option, or the markers the
map names that the file lacks).
"""
from __future__ import annotations

import argparse
import sys
from typing import Sequence

from kw_mocap_node.estimation import METHODS, THESIS_FIXED_B1, THESIS_FIXED_MS, compare_swing, estimate, swing_samples
from kw_mocap_node.kinematics import DEFAULT_CUTOFF_HZ, DEFAULT_SLOPE
from kw_mocap_node.planar import SkeletonMapError
from kw_mocap_node.synthetic import write_synthetic_csv
from kw_mocap_node.trial import add_reader_options, load_trial, reader_options
from kw_mocap_node.vicon.reader import ViconFormatError


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of kw_estimate."""
    ap = argparse.ArgumentParser(prog="kw_estimate", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    e = sub.add_parser("estimate", help="estimate parameters from the swing phases of a trial")
    e.add_argument("csv", help="the trial: a Vicon CSV export or a C3D file")
    e.add_argument("--map", help="skeleton map YAML (default: the synthetic marker layout)")
    add_reader_options(e)
    e.add_argument("--method", choices=METHODS, default="llse",
                   help="llse: the thesis's Eq. 4.4; bounded: physical parameters; weak: weak form, robust to noise")
    e.add_argument("--ms", type=float, default=THESIS_FIXED_MS, help="fixed shank mass, kg")
    e.add_argument("--b1", type=float, default=THESIS_FIXED_B1, help="fixed b1, m")
    e.add_argument("--g", type=float, default=9.81)
    e.add_argument("--cutoff", type=float, default=DEFAULT_CUTOFF_HZ, help="low-pass cutoff, Hz (0: no filter)")
    e.add_argument("--margin", type=float, default=0.02, help="seconds left out at both ends of each swing phase")
    e.add_argument("--phases", help="comma-separated swing-phase indices (default: all)")
    e.add_argument("--slope", type=float, default=DEFAULT_SLOPE,
                   help="ramp angle, rad (heel-strike detection; default: the model's default preset's, %(default)s)")
    e.add_argument("--compare", metavar="PNG", help="also simulate the first chosen swing phase and plot it (Fig. 4-12)")
    s = sub.add_parser("synth", help="write a synthetic Vicon CSV of a simulated walk")
    s.add_argument("out")
    s.add_argument("--rate", type=float, default=100.0)
    s.add_argument("--duration", type=float, default=3.0)
    s.add_argument("--noise", type=float, default=0.0, help="marker noise std, m")
    s.add_argument("--gap-rate", type=float, default=0.0)
    s.add_argument("--gap-length", type=int, default=3)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--plane-rotation", type=float, default=0.2822, help="rad about the vertical")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``kw_estimate``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "synth":
            walk = write_synthetic_csv(args.out, rate=args.rate, duration=args.duration, noise=args.noise,
                                       gap_rate=args.gap_rate, gap_length=args.gap_length, seed=args.seed,
                                       plane_rotation=args.plane_rotation)
            print(f"wrote {args.out}: {walk.time.size} frames at {args.rate:g} Hz, {len(walk.events)} events")
            return 0
        trial = load_trial(args.csv, args.map, cutoff=args.cutoff or None, slope=args.slope, **reader_options(args))
        kin = trial.kin
        for line in trial.report:
            print(f"{args.csv}: {line}")
        phases = None
        if args.phases:
            try:
                phases = [int(x) for x in args.phases.split(",")]
            except ValueError:
                raise ValueError(f"--phases: expected comma-separated integers, got {args.phases!r}") from None
            n = len(kin.swing_segments())
            bad = [i for i in phases if not 0 <= i < n]
            if bad:
                raise ValueError(f"--phases: {bad} out of range; the trial has {n} swing phases")
        samples = swing_samples(kin, margin=args.margin, phases=phases)
        est = estimate(args.method, samples, kin.rate, ms=args.ms, b1=args.b1, g=args.g)
        print(f"{args.csv}: plane rotation {kin.plane_rotation:.4f} rad, {len(kin.swing_segments())} swing phases, {len(kin.events)} events")
        print(est.summary())
        if args.compare:
            cmp = compare_swing(kin, phases[0] if phases else 0)
            cmp.plot(args.compare)
            print(f"comparison: RMS q1 {cmp.rms[0]:.4g}, q2 {cmp.rms[1]:.4g}, q3 {cmp.rms[2]:.4g} rad; "
                  f"swing {cmp.measured_duration:.3f} s measured, {cmp.simulated_duration:.3f} s simulated; plot {args.compare}")
        return 0
    except (ViconFormatError, SkeletonMapError, ValueError, OSError, IndexError) as exc:
        print(f"kw_estimate: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
