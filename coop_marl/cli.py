"""The ``coop-marl`` command line.

Every subcommand checks its input before any episode runs or any file is written: a bad value is
one line on stderr naming it, what was expected and the fix, and exit code 2; a run that failed
exits 1. ``--debug`` shows the traceback instead (and the tracebacks of failed episodes).
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
from pathlib import Path

from .argtypes import output_folder, whole

#: the video formats ``coop-marl render`` writes
RENDER_FORMATS = {".gif": "an animated GIF", ".png": "an animated PNG", ".mp4": "MP4 (needs imageio-ffmpeg)"}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line: ``coop-marl leaderboard: argument --seeds: … (see --help)``."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _demo(args: argparse.Namespace) -> int:
    import numpy as np

    from .env import parallel_env

    env = parallel_env(args.scenario, max_cycles=args.steps)  # a bad scenario: ScenarioError (exit 2)
    obs, infos = env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    vmax = env.robot.velocity_array
    while env.agents:
        actions = {a: 0.1 * rng.uniform(-1, 1, env.robot.dof) * vmax for a in env.agents}
        obs, rewards, terminated, truncated, infos = env.step(actions)
    s = env.scenario
    print(f"{s.id}: {s.num_arms} {s.robot} arms, {env.topology.num_links} links, "
          f"{args.steps} steps of small random commands (seed {args.seed})")
    print(f"{'agent':<8} {'tracking error [m]':>19} {'manipulability':>15} {'min distance [m]':>17}")
    for agent, info in infos.items():
        print(f"{agent:<8} {info['tracking_error']:>19.4f} {info['manipulability']:>15.4f} "
              f"{info['min_obstacle_distance']:>17.3f}")
    env.close()
    return 0


def _render(args: argparse.Namespace) -> int:
    import importlib.util

    from .benchmark.render import render_episode
    from .errors import CoopMarlError
    from .task.scenario import load_scenario

    suffix = Path(args.out).suffix.lower()
    if suffix not in RENDER_FORMATS:
        raise CoopMarlError(f"--out {args.out!r}: {suffix or 'no extension'} is not a format render writes; "
                            f"give a file ending in {', '.join(RENDER_FORMATS)}")
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise CoopMarlError(f"--out {args.out!r}: MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg), or write a .gif")
    if Path(args.out).parent != Path("") and not Path(args.out).parent.is_dir():
        raise CoopMarlError(f"--out {args.out!r}: the folder {str(Path(args.out).parent)!r} does not exist; create it first")
    scenario = load_scenario(args.scenario)
    steps = args.steps if args.steps is not None else scenario.max_cycles
    path = render_episode(args.scenario, args.policy, args.out, seed=args.seed, steps=steps, every=args.every,
                          progress=not args.no_progress)
    print(f"wrote {path}")
    return 0


def _scenario(args: argparse.Namespace) -> int:
    import json

    from .task import schema
    from .task.scenario import load_scenario

    if args.action == "schema":
        print(json.dumps(schema.json_schema(), indent=1) if args.json else schema.markdown())
        return 0
    s = load_scenario(args.name)
    print(json.dumps({k: v for k, v in s.to_dict().items()}, indent=1))
    return 0


def _checkpoint(args: argparse.Namespace) -> int:
    from .errors import CoopMarlError
    from .learning.learned import convert_checkpoint

    settings = {k: getattr(args, k) for k in ("scenario", "mode", "base", "scale", "space")}
    try:
        src = Path(args.src)
        model = src / "model.zip" if src.is_dir() else src
        if any(settings.values()) and not model.is_file():
            raise CoopMarlError(f"checkpoint {args.src!r} not found: expected an SB3 model.zip (or a folder with one)")
        bare = model.is_file() and not (model.parent / "config.json").is_file()
        if bare and not any(settings.values()):
            raise CoopMarlError(f"{str(model)!r} has no config.json beside it (SB3's own save, not coop-marl train's): give the "
                                "settings it trained with: --scenario NAME --mode residual|scratch [--base qp|qp_observer "
                                "--scale ALPHA --space joint|null]")
        if any(settings.values()) and not bare:
            raise CoopMarlError(f"{args.src!r} is a coop-marl run with its config.json, which records its settings; "
                                "leave --scenario, --mode, --base, --scale and --space out")
        out = convert_checkpoint(args.src, args.out, settings if bare else None)
    except (CoopMarlError, OSError) as e:
        print(f"coop-marl checkpoint convert: {e}", file=sys.stderr)
        return 2
    print(f"wrote {out / 'policy.json'} and {out / 'policy.safetensors'}")
    return 0


def _overrides(items: list[str], algorithms: list[str]) -> dict:
    """``--set KEY=VALUE`` items as hyper-parameter overrides, each key one of ``algorithms``' own."""
    import ast

    from .errors import CoopMarlError, nearest
    from .learning.algorithms import ALGORITHMS

    keys = {k for a in algorithms for k in ALGORITHMS[a].all_keys}
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in keys:
            hint = nearest(key, keys) if sep else ""
            raise CoopMarlError(f"--set {item!r}{hint}: expected KEY=VALUE with KEY one of {sorted(keys)} (the "
                                f"hyper-parameters of {algorithms})")
        if any(ALGORITHMS[a].all_keys.get(key) is str for a in algorithms):
            overrides[key] = value  # a word: its choices are checked with the other values
            continue
        try:
            overrides[key] = ast.literal_eval(value.replace("_", ""))
        except (ValueError, SyntaxError):
            raise CoopMarlError(f"--set {item!r}: {value!r} is not a number or a list of numbers") from None
    return overrides


def _train(args: argparse.Namespace) -> int:

    from .benchmark.leaderboard import resolve_scenarios
    from .errors import CoopMarlError, nearest
    from .learning.algorithms import ALGORITHMS
    from .learning.train import RunSpec, plot_curves, train

    if args.address is not None and args.backend != "ray":
        raise CoopMarlError(f"--address {args.address!r} is for the Ray backend; add --backend ray, or leave --address out")
    unknown = [a for a in args.algorithms if a not in ALGORITHMS]
    if unknown:
        said = ", ".join(f"{a!r}{nearest(a, ALGORITHMS)}" for a in unknown)
        raise CoopMarlError(f"--algorithms {said}: expected some of {list(ALGORITHMS)}")
    overrides = _overrides(args.set, args.algorithms)
    if args.steps is not None:
        overrides["total_steps"] = args.steps
    from .learning.randomise import expand_split, is_split
    from .task.scenario import parse_name

    for item in args.scenarios:
        if ":" in item and not Path(item).is_file():
            try:
                spec = parse_name(item)  # the check every door makes
            except CoopMarlError as e:
                raise CoopMarlError(f"--scenarios {item}: {e}") from None
            if spec.kind == "test":
                raise CoopMarlError(f"--scenarios {item}: the test split is held out, never trained on; train on "
                                    f"{spec.family}:train (one run per robot) or {spec.family}:train@ROBOT, and score the "
                                    f"runs on {item} with coop-marl leaderboard")
    splits = [s for item in args.scenarios if is_split(item) for s in expand_split(item)]  # domain randomisation
    rest = [item for item in args.scenarios if not is_split(item)]
    if splits and rest and args.mix:
        raise CoopMarlError(f"--mix of a family's train split ({', '.join(s.name for s in splits)}) and fixed scenarios "
                            f"({', '.join(rest)}): mix splits with splits (copy c draws from split c mod S), or scenarios with scenarios")
    scenarios = resolve_scenarios(rest, False) if rest else []
    if args.mix and splits:  # one generalist per robot over the families' splits
        by_robot: dict[str, list] = {}
        for s in splits:
            by_robot.setdefault(s.robot, []).append(s)
        groups = list(by_robot.values())
    else:
        groups = ([scenarios] if args.mix else [[s] for s in scenarios]) + [[s] for s in splits]
    specs = [RunSpec.make(a, g, seed, args.hyperparams, **{k: v for k, v in overrides.items() if k in ALGORITHMS[a].all_keys})
             for g in groups for a in args.algorithms for seed in args.seeds]
    output_folder(args.out)  # every run checked: before the first one starts
    runs = []
    if args.backend == "ray":  # one Ray task per run, each stepping its copies in its own process
        from .benchmark.distributed import run_on_ray
        from .learning.train import TrainTask, run_task

        print(f"{len(specs)} runs as Ray tasks: {', '.join(s.name for s in specs)}", file=sys.stderr, flush=True)
        board = str(args.tensorboard.resolve()) if args.tensorboard is not None else None
        tasks = [TrainTask(spec, str(args.out.resolve()), not args.restart, args.learn_threads, board) for spec in specs]
        runs = [Path(r) for r in run_on_ray(tasks, args.address, fn=run_task)]
    for k, spec in enumerate(specs if args.backend != "ray" else [], 1):
        print(f"[{k}/{len(specs)}] {spec.name}: a budget of {spec.params['total_steps']} agent-steps (rounded up to whole "
              "rollouts)", file=sys.stderr, flush=True)
        runs.append(train(spec, args.out, resume=not args.restart, progress=not args.no_progress, learn_threads=args.learn_threads,
                          tensorboard=args.tensorboard))
    curves = plot_curves(runs, args.out / "curves.png")
    from .learning.train import run_summary

    for run in runs:
        print(run_summary(run))
    print(f"learning curves: {curves}")
    return 0


def _train_arguments(tr: argparse.ArgumentParser) -> None:
    """The train command's options."""
    from .learning.algorithms import ALGORITHMS

    tr.add_argument("--scenarios", nargs="+", default=["ring4"], help="names, paths, tags, or a family's train split "
                    "(channel:train: one run group per robot, each copy drawn anew at every reset; channel:train@iiwa) "
                    "(default: %(default)s)")
    tr.add_argument("--algorithms", nargs="+", default=list(ALGORITHMS),
                    help="; ".join(f"{a.name}: {a.summary}" for a in ALGORITHMS.values()) + " (default: all)")
    tr.add_argument("--seeds", nargs="+", type=whole(0), default=[0], help="training seeds (default: %(default)s)")
    tr.add_argument("--mix", action="store_true", help="one run per algorithm and seed over all the scenarios (a "
                    "generalist; copy c of the vector env runs scenario c mod S) instead of one run per scenario; over "
                    "families' train splits, one run per robot")
    tr.add_argument("--steps", type=whole(1), default=None, help="agent-steps per run, rounded up to whole rollouts (n_steps × the copies' arms) as SB3 trains "
                    "(default: total_steps of the hyper-parameter file)")
    tr.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="override hyper-parameters of the file, e.g. --set num_envs=4 learning_rate=1e-4")
    tr.add_argument("--hyperparams", type=Path, default=None,
                    help="a hyper-parameter TOML file (default: the package's coop_marl/learning/hyperparams.toml)")
    tr.add_argument("--out", type=Path, default=Path("runs"), help="folder of the run folders (default: %(default)s)")
    tr.add_argument("--tensorboard", type=Path, default=None, metavar="DIR",
                    help="also log each run with SB3's logger as TensorBoard event files into DIR/<run> "
                    "(tensorboard --logdir DIR shows them)")
    tr.add_argument("--learn-threads", type=whole(1), default=None, metavar="N",
                    help="torch threads while learning (default: the cores this process may use, at most 4; "
                    "give 1 to trainings run side by side)")
    tr.add_argument("--backend", choices=["local", "ray"], default="local",
                    help="train the runs one after another here, or each as a Ray task (the ray extra)")
    tr.add_argument("--address", default=None, help="Ray cluster address (with --backend ray; default: a local Ray)")
    tr.add_argument("--restart", action="store_true", help="train afresh instead of resuming a saved run")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    tr.set_defaults(func=_train)


@functools.cache
def _parser() -> argparse.ArgumentParser:
    """The command line's parser, built once per process (argparse's help strings cost
    translation lookups each time a parser is built)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks (of input errors and failed episodes)")
    parser = _Parser(prog="coop-marl", parents=[common], description="coop_marl: cooperating robot arms as a PettingZoo "
                                     "environment; benchmark, train and inspect from the command line.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(name: str, **kw) -> argparse.ArgumentParser:
        """A subcommand's parser, with the options every subcommand has (``--debug``)."""
        return sub.add_parser(name, parents=[common], **kw)

    demo = command("demo", help="a short seeded rollout of a scenario, printing its metrics")
    demo.add_argument("--scenario", default="ring4", help="a bundled name or a .toml path (default: %(default)s)")
    demo.add_argument("--steps", type=whole(1), default=200, help="steps to run (default: %(default)s)")
    demo.add_argument("--seed", type=whole(0), default=0, help="reset seed (default: %(default)s)")
    demo.set_defaults(func=_demo)
    board = command("leaderboard", help="policies × benchmark scenarios × seeds → tables, JSON/CSV, plots")
    from .benchmark.leaderboard import add_arguments
    from .benchmark.leaderboard import main as leaderboard_main

    add_arguments(board)
    board.set_defaults(func=leaderboard_main)

    bench = command("bench", help="speed and scaling against the PyBullet and solver floors")
    from .benchmark.bench import add_arguments as bench_arguments
    from .benchmark.bench import main as bench_main

    bench_arguments(bench)
    bench.set_defaults(func=bench_main)

    _train_arguments(command("train", help="train the learned baselines (residual PPO on qp and qp_observer, PPO, ...) per "
                             "scenario or on a mix, resumable, with learning curves"))

    ckpt = command("checkpoint", help="checkpoint tools: convert a trusted SB3 run to the data-only format")
    ckpt_sub = ckpt.add_subparsers(dest="action", required=True)
    convert = ckpt_sub.add_parser(
        "convert", help="write policy.json + policy.safetensors from an SB3 run (model.zip + config.json); "
        "this unpickles model.zip, so run it only on files you trust")
    convert.add_argument("src", help="the SB3 run folder or its model.zip")
    convert.add_argument("--out", default=None, help="folder for the converted checkpoint (default: the run's own)")
    convert.add_argument("--scenario", default=None, help="for a bare SB3 model.zip (no config.json): the scenario it trained on")
    convert.add_argument("--mode", default=None, choices=["residual", "scratch"], help="for a bare model.zip: vector_env's mode")
    convert.add_argument("--base", default=None, choices=["qp", "qp_observer"], help="for a bare residual model.zip: its base (default qp)")
    convert.add_argument("--scale", type=float, default=None, help="for a bare residual model.zip: its α (default 0.2)")
    convert.add_argument("--space", default=None, choices=["joint", "null"], help="for a bare residual model.zip: where it acts (default joint)")
    convert.set_defaults(func=_checkpoint)

    render = command("render", help="an episode of a scenario under a policy to a GIF, animated PNG or MP4")
    render.add_argument("--scenario", default="ring4", help="a bundled name or a .toml path (default: %(default)s)")
    render.add_argument("--policy", default="qp", help="a policy name, learned ones as name=checkpoint (default: %(default)s)")
    render.add_argument("--seed", type=whole(0), default=0, help="reset seed (default: %(default)s)")
    render.add_argument("--steps", type=whole(1), default=None, help="steps to render (default: the scenario's episode, max_cycles)")
    render.add_argument("--every", type=whole(1), default=3, help="keep one frame in this many steps (default: %(default)s)")
    render.add_argument("--out", type=str, default="episode.gif",
                        help="output file: " + ", ".join(f"{k} ({v})" for k, v in RENDER_FORMATS.items()) +
                        "; any other extension is refused (default: %(default)s)")
    render.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    render.set_defaults(func=_render)
    scen = command("scenario", help="scenario files: the schema of their keys, or a scenario resolved")
    scen_sub = scen.add_subparsers(dest="action", required=True)
    sch = scen_sub.add_parser("schema", help="every table and key with its type and default (Markdown, or --json)")
    sch.add_argument("--json", action="store_true", help="a JSON Schema for TOML editors instead of Markdown")
    sch.set_defaults(func=_scenario)
    show = scen_sub.add_parser("show", help="a scenario with every default filled in, as JSON")
    show.add_argument("name", help="a bundled name or a .toml path")
    show.set_defaults(func=_scenario)
    parser.commands = sub.choices  # each subcommand's parser by name, for its errors
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # (argparse says so as the top command; the subcommand's help is the one to see)
        parser.commands[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
    from .errors import CoopMarlError

    if getattr(args, "debug", False):
        os.environ["COOP_MARL_DEBUG"] = "1"  # failed episodes print their tracebacks, in worker processes too
        return args.func(args)
    try:
        return args.func(args)
    except CoopMarlError as e:  # a user's mistake: its message, not a traceback
        print(f"coop-marl {args.command}: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (coop-marl scenario schema | head): stop quietly, as other tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # (Python's flush at exit would fail again)
        return 128 + 13  # killed by SIGPIPE, as the shell counts it


if __name__ == "__main__":
    sys.exit(main())
