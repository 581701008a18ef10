"""``assemlm``: one sub-command per registered stage, plus project helpers.

assemlm stages                  list the stages (the registry)
assemlm <stage>                 run a stage with ./params.yaml (what dvc.yaml calls)
assemlm dvc-yaml [--check]      write (or check) dvc.yaml from the registry
assemlm results [--check]       write (or check) docs/results.md from metrics/ and the released models
assemlm params [--profile P] [-S key=value ...] [--dvc-args]
                                validate settings and print them (or as dvc -S args)
assemlm assets list|preview|fetch   look into the asset store (see assemlm.assets.cli)
assemlm bench preview|stats         look into the AssemBench shards (see assemlm.bench.cli)
assemlm compare [--stage S] [--last N] [--metrics REGEX] [--json]
                                MLflow runs side by side: the params and metrics that differ
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

import yaml
from rich.console import Console
from rich.table import Table

from assemlm.assets.cli import add_assets_commands
from assemlm.bench.cli import add_bench_commands
from assemlm.compare import add_compare_command
from assemlm.config import PARAMS_FILE, ParamsError, flatten, profile_overrides
from assemlm.emptiness import ALLOW_EMPTY_ENV, MAX_REJECTED_ENV
from assemlm.log import configure, print_error
from assemlm.predict.cli import add_predict_command
from assemlm.stages import STAGE_BY_NAME, dvc_yaml_text, load_stage_params, run_stage, stage_order
from assemlm.supervise import supervised

err = Console(stderr=True)


def parse_override(text: str) -> tuple[str, object]:
    """``"sft.lr=1e-4"`` -> ``("sft.lr", 0.0001)``; the value is read as YAML."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ParamsError(f"override {text!r}: expected key=value")
    try:
        return key.strip(), yaml.safe_load(value)
    except yaml.YAMLError as exc:
        raise ParamsError(f"override {text!r}: the value is not valid YAML ({' '.join(str(exc).split())})") from None


def hydra_value(value: object) -> str:
    """``value`` in the Hydra override grammar that ``dvc exp run -S`` parses."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(hydra_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}:{hydra_value(v)}" for k, v in value.items()) + "}"
    raise ParamsError(f"cannot write {value!r} as a dvc -S override")


def params_file(given: str | None) -> Path:
    """The settings file: ``given``, else ``./params.yaml`` (what DVC stage commands read, in
    a ``dvc exp run --temp`` copy too), else that of the nearest folder above holding one."""
    if given is not None:
        return Path(given)
    if Path(PARAMS_FILE).is_file():
        return Path(PARAMS_FILE)
    here = Path.cwd().resolve()
    for folder in here.parents:
        if (folder / PARAMS_FILE).is_file():
            return folder / PARAMS_FILE
    raise FileNotFoundError(f"no {PARAMS_FILE} in {here} or above; run from a workspace or pass --params")


def cmd_stages(args: argparse.Namespace) -> int:
    table = Table(title="AssemLM stages (dvc.yaml order)")
    table.add_column("stage", no_wrap=True)
    for col in ("params", "deps", "outs", "metrics", "what it does"):
        table.add_column(col)
    for name in stage_order():
        s = STAGE_BY_NAME[name]
        table.add_row(name, ", ".join(s.params), ", ".join(s.deps), ", ".join(s.outs), s.metrics, s.description)
    Console().print(table)
    return 0


def cmd_stage(args: argparse.Namespace) -> int:
    from assemlm.workspace import workspace_root

    if args.allow_empty:
        os.environ[ALLOW_EMPTY_ENV] = "1"
    if getattr(args, "max_rejected", None) is not None:
        os.environ[MAX_REJECTED_ENV] = args.max_rejected
    params_path = params_file(args.params).resolve()
    params = load_stage_params(params_path)
    if getattr(args, "paths", None):
        from assemlm.replay.stage import replay_paths

        return replay_paths(args, params)
    run_stage(args.command, params, workdir=params_path.parent, tracking_root=workspace_root(params_path.parent))
    return 0


def cmd_results(args: argparse.Namespace) -> int:
    from assemlm.results import write_results
    from assemlm.workspace import workspace_root

    up_to_date, path = write_results(workspace_root(Path.cwd()), check=args.check)
    if not up_to_date:
        err.print(f"[red]{path} differs from the committed metrics; run `assemlm results`[/red]")
        return 1
    print(f"{path} {'matches the metrics' if args.check else 'written'}")
    return 0


def cmd_dvc_yaml(args: argparse.Namespace) -> int:
    path = Path(args.output)
    text = dvc_yaml_text()
    if args.check:
        if not path.exists() or path.read_text() != text:
            err.print(f"[red]{path} differs from the stage registry; run `assemlm dvc-yaml`[/red]")
            return 1
        print(f"{path} matches the stage registry")
        return 0
    path.write_text(text)
    print(f"wrote {path}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    overrides = dict(parse_override(o) for o in args.set)
    path = params_file(args.params)
    params = load_stage_params(path, profile=args.profile, overrides=overrides)
    if args.dvc_args:
        chosen = (profile_overrides(args.profile, path.resolve().parent) if args.profile else {}) | overrides
        print(" ".join(f"-S {shlex.quote(f'{k}={hydra_value(v)}')}" for k, v in chosen.items()))
    else:
        print(yaml.safe_dump(params.model_dump(mode="json"), sort_keys=False), end="")
        err.print(f"[green]valid[/green] ({len(flatten(params.model_dump()))} settings)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="assemlm", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more messages (-vv: debug everything)")
    parser.add_argument(
        "-q", "--quiet", action="count", default=0, help="warnings only, no progress (-qq: errors only)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("stages", help="list the registered stages").set_defaults(func=cmd_stages)
    for name in stage_order():
        p = sub.add_parser(name, help=STAGE_BY_NAME[name].description, description=STAGE_BY_NAME[name].description)
        p.add_argument("--params", help="settings file (default: params.yaml of the workspace)")
        if name == "ingest":
            p.add_argument(
                "--max-rejected",
                metavar="N|P%",
                help=f"fail (exit 1, after writing the report) when more than N objects, or P%% of them, "
                f"are rejected; also {MAX_REJECTED_ENV}",
            )
        p.add_argument(
            "--allow-empty",
            action="store_true",
            help=f"accept an empty output (a source with no accepted object, a split with no steps); "
            f"also {ALLOW_EMPTY_ENV}=1",
        )
        if name == "replay":
            from assemlm.replay.cli import add_replay_arguments

            add_replay_arguments(p)
        p.set_defaults(func=cmd_stage)
    p = sub.add_parser("dvc-yaml", help="write dvc.yaml from the stage registry")
    p.add_argument("--check", action="store_true", help="only check that dvc.yaml is up to date")
    p.add_argument("--output", default="dvc.yaml")
    p.set_defaults(func=cmd_dvc_yaml)
    p = sub.add_parser("results", help="write docs/results.md from metrics/*.json and the released models")
    p.add_argument("--check", action="store_true", help="only check that docs/results.md is up to date")
    p.set_defaults(func=cmd_results)
    p = sub.add_parser("params", help="validate and print the settings")
    p.add_argument("--params", help="settings file (default: params.yaml of the workspace)")
    p.add_argument("--profile", help="merge profile <name> (profiles/<name>.yaml, or a YAML file) over params.yaml")
    p.add_argument("-S", "--set", action="append", default=[], metavar="KEY=VALUE", help="override a setting")
    p.add_argument("--dvc-args", action="store_true", help="print the profile/overrides as `dvc exp run` -S args")
    p.set_defaults(func=cmd_params)
    add_assets_commands(sub.add_parser("assets", help="look into the asset store: list, preview, fetch"))
    add_bench_commands(sub.add_parser("bench", help="look into the AssemBench shards: preview, stats"))
    add_compare_command(sub.add_parser("compare", help="MLflow runs side by side: what differs"))
    add_predict_command(sub.add_parser("predict", help="predict assembly poses with a trained AssemLM"))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command in this process; returns its exit status."""
    return dispatch(parse(argv))


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The parsed command line, with logging set up for its ``-v``/``-q``."""
    args = build_parser().parse_args(argv)
    if args.verbose or args.quiet:
        configure(args.verbose - args.quiet)
    else:
        configure()
    return args


def entry() -> None:
    """The ``assemlm`` executable: stage commands run supervised (:mod:`assemlm.supervise`:
    nothing they start outlives them), the others as :func:`main`."""
    args = parse()
    if args.func is cmd_stage:
        sys.exit(supervised(lambda: dispatch(args)))
    sys.exit(dispatch(args))


def dispatch(args: argparse.Namespace) -> int:
    try:
        return args.func(args)
    except ParamsError as exc:
        print_error(exc)
        return 2
    except (FileNotFoundError, ValueError) as exc:
        if os.environ.get("ASSEMLM_DEBUG"):
            raise
        print_error(exc)
        return 1


if __name__ == "__main__":
    entry()
