"""``make_scene_bag``: record a simulated Kinect scene (with its ground truth) as a rosbag2.

    make_scene_bag box bags/box                      # 12 alone, 6 approach, 12 hold frames
    make_scene_bag chair /tmp/chair --seed 3 --hold 60 --storage sqlite3
    make_scene_bag --random 20 --seed 100 /tmp/population   # scenes of seeds 100..119
    make_scene_bag --random 1 --seed 117 /tmp/one --noise static   # one of them again

The ground truth is written beside the bag as ``<bag>.ground_truth.json``; a random scene (from
``loadshare_ros.sim.population``, 30 alone, 6 approach, 12 hold frames) also gets its cell as a
ROS 2 parameter file ``<bag>.params.yaml``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from loadshare_ros.core.rosbag import BagError
from loadshare_ros.sim import population
from loadshare_ros.sim.cell import cell_params_yaml
from loadshare_ros.sim.scenes import DEFAULT_CAMERA, SCENES, FrameLayout, make_scene
from loadshare_ros.sim.sequence import KINECT, RATE_HZ, ground_truth_path, write_scene_bag

RANDOM_USAGE = "make_scene_bag --random N [--seed S] [--noise static|independent|mixed] [...] OUTDIR"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="make_scene_bag",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        epilog=f"random scenes: {RANDOM_USAGE} (make_scene_bag --random 1 --help)",
    )
    p.add_argument("scene", choices=sorted(SCENES), help="scene to simulate")
    p.add_argument("output", type=Path, help="bag directory to create (must not exist)")
    p.add_argument("--seed", type=int, default=0, help="noise seed: the same seed gives the same bytes")
    p.add_argument("--alone", type=int, default=FrameLayout.alone, help="frames of the object alone")
    p.add_argument("--approach", type=int, default=FrameLayout.approach, help="frames of the hand closing in")
    p.add_argument("--hold", type=int, default=FrameLayout.hold, help="frames from the touch on, hand still")
    xyz = ("X", "Y", "Z")
    p.add_argument(
        "--camera-position",
        type=float,
        nargs=3,
        default=DEFAULT_CAMERA[0],
        metavar=xyz,
        help="camera position in the world (z up, floor at z = 0) [m]",
    )
    p.add_argument(
        "--camera-target",
        type=float,
        nargs=3,
        default=DEFAULT_CAMERA[1],
        metavar=xyz,
        help="point the camera looks at [m]",
    )
    p.add_argument("--rate", type=float, default=RATE_HZ, help="frame rate of the stamps [Hz]")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="rosbag2 storage")
    p.add_argument("--no-compress", action="store_true", help="write without zstd compression")
    return p


def random_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="make_scene_bag --random",
        usage=RANDOM_USAGE,
        description="record N scenes of the random population (scene i: seed S + i)",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--random", type=int, required=True, metavar="N", help="number of scenes")
    p.add_argument("output", type=Path, help="directory of the bags (created if missing)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first scene (also its noise seed)")
    p.add_argument(
        "--noise",
        choices=(*sorted(population.NOISE_MODELS), "mixed"),
        default="mixed",
        help="depth noise: static field, independent per frame, or drawn per scene",
    )
    lay = population.POPULATION_LAYOUT
    p.add_argument("--alone", type=int, default=lay.alone, help="frames of the object alone")
    p.add_argument("--approach", type=int, default=lay.approach, help="frames of the hand closing in")
    p.add_argument("--hold", type=int, default=lay.hold, help="frames from the touch on, hand still")
    p.add_argument("--rate", type=float, default=RATE_HZ, help="frame rate of the stamps [Hz]")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="rosbag2 storage")
    p.add_argument("--no-compress", action="store_true", help="write without zstd compression")
    return p


def main_random(argv: list[str]) -> int:
    args = random_parser().parse_args(argv)
    try:
        if args.random < 1:
            raise ValueError(f"--random must be >= 1, got {args.random}")
        if args.rate <= 0:
            raise ValueError(f"--rate must be > 0, got {args.rate}")
        layout = FrameLayout(args.alone, args.approach, args.hold)
        args.output.mkdir(parents=True, exist_ok=True)
        noise = None if args.noise == "mixed" else population.NOISE_MODELS[args.noise]
        for seed in range(args.seed, args.seed + args.random):
            start = time.perf_counter()
            draw = population.draw(seed, noise)
            scene = population.build(draw, layout)
            bag = args.output / scene.name
            write_scene_bag(
                bag, scene, population.kinect_model(draw), seed, args.storage, not args.no_compress, args.rate
            )
            params = bag.with_name(bag.name + ".params.yaml")
            params.write_text(cell_params_yaml(scene))
            size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
            print(
                f"{bag}: seed {seed}, {draw.kind}{f' ({draw.style})' if draw.style else ''}, "
                f"{layout.count} frames, noise persistence {draw.noise_persistence:.2f}, camera "
                f"{draw.camera_distance:.2f} m away {draw.camera_height:.2f} m high, grasp "
                f"{draw.grasp_part} {draw.grasp_side}, {size:.1f} MB, {time.perf_counter() - start:.1f} s",
                flush=True,
            )
    except (BagError, ValueError, RuntimeError) as exc:
        print(f"make_scene_bag: error: {exc}", file=sys.stderr)
        return 2
    return 0


def record_random_scene(
    seed: int, folder: Path, alone: int, hold: int, approach: int = 6, noise: str = "independent"
) -> tuple[Path, dict]:
    """Record population scene ``seed`` into the empty ``folder``, as ``--random 1`` does: ``alone``
    frames of the object alone, ``approach`` of the hand closing in, ``hold`` held. Returns the bag
    and its ground truth.

    Raises:
        RuntimeError: the recording failed (the reason is printed).
    """
    argv = ["--random", "1", "--seed", str(seed), "--noise", noise, "--alone", str(alone)]
    argv += ["--approach", str(approach), "--hold", str(hold), str(folder)]
    if main_random(argv) != 0:
        raise RuntimeError(f"make_scene_bag {' '.join(argv)} failed")
    bag = next(p for p in Path(folder).iterdir() if p.is_dir())
    return bag, json.loads(bag.with_name(bag.name + ".ground_truth.json").read_text())


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a == "--random" or a.startswith("--random=") for a in argv):
        return main_random(argv)
    args = parser().parse_args(argv)
    try:
        layout = FrameLayout(args.alone, args.approach, args.hold)
        scene = make_scene(args.scene, layout, (tuple(args.camera_position), tuple(args.camera_target)))
        if args.rate <= 0:
            raise ValueError(f"--rate must be > 0, got {args.rate}")
        start = time.perf_counter()
        truth = write_scene_bag(
            args.output, scene, KINECT, args.seed, args.storage, not args.no_compress, args.rate
        )
    except (BagError, ValueError) as exc:
        print(f"make_scene_bag: error: {exc}", file=sys.stderr)
        return 2
    size = sum(f.stat().st_size for f in args.output.iterdir()) / 1e6
    frames = truth["frames"]
    print(
        f"{args.output}: {frames['count']} frames of '{args.scene}' (alone {frames['alone']}, approach "
        f"{frames['approach']}, touch {frames['touch']}, hold {frames['hold']}), {size:.1f} MB, "
        f"{time.perf_counter() - start:.1f} s; ground truth {ground_truth_path(args.output)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
