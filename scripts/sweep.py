"""``stairclimb sweep``: randomized missions on a local process pool or a Ray cluster.

Appends one JSON line per finished run to ``DIR/results.jsonl``; restarted with the same
arguments it skips the finished runs. Writes ``DIR/summary.json`` and
``DIR/success_rise_turn.png`` and prints a table of success rates per factor.
"""

from __future__ import annotations

import argparse
import sys

from scripts.common import add_config_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(
        parser,
        config_help="YAML with a 'sweep' section (ranges) and a 'base' run config",
        set_help="override a sweep range, e.g. --set sweep.rise=[0.08,0.12]",
    )
    parser.add_argument("--n", type=int, default=20, help="number of missions")
    parser.add_argument(
        "--seed", type=int, default=0, help="sweep seed (per-run seeds derive from it)"
    )
    parser.add_argument("--workers", type=int, default=1, help="parallel processes")
    parser.add_argument("--backend", choices=("local", "ray"), default="local")
    parser.add_argument("--ray-address", default=None, help="Ray cluster address (default: local)")
    parser.add_argument("--out", required=True, metavar="DIR", help="output directory")


def run(args: argparse.Namespace) -> int:
    from models.config_io import from_dict, load_yaml, merge, parse_overrides
    from models.errors import ConfigError
    from scripts.common import prepare_out_dir, write_json
    from sim import sweep

    if args.n < 1:
        raise ConfigError("--n", args.n, "at least 1")
    if args.workers < 1:
        raise ConfigError("--workers", args.workers, "at least 1")
    data = load_yaml(args.config) if args.config else {}
    data = merge(data, parse_overrides(args.overrides))
    unknown = set(data) - {"sweep", "base"}
    if unknown:
        key = sorted(unknown)[0]
        raise ConfigError(key, data[key], "unknown key; known: ['base', 'sweep']")
    sweep_data = dict(data.get("sweep", {}))
    if "base" in data:
        sweep_data["base"] = data["base"]
    cfg = from_dict(sweep.SweepConfig, sweep_data, prefix="sweep")
    out = prepare_out_dir(args.out)
    runs = sweep.plan_runs(cfg, args.n, args.seed)

    def progress(done: int, total: int, rec: dict) -> None:
        width = 30
        filled = int(width * done / total)
        status = (
            "error"
            if "error" in rec
            else (
                "top" if rec["report"].get("reached_top") else rec["report"].get("reason", "failed")
            )
        )
        sys.stderr.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} "
            f"run {rec['run']}: {status[:40]:<40}"
        )
        sys.stderr.flush()

    try:
        records = sweep.execute(
            runs,
            out,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            progress=progress,
        )
    finally:
        sys.stderr.write("\n")
    mine = [records[r["run"]] for r in runs if r["run"] in records]
    summary = sweep.summarize(mine)
    summary["args"] = {
        "n": args.n,
        "seed": args.seed,
        "workers": args.workers,
        "backend": args.backend,
    }
    write_json(out / "summary.json", summary)
    sweep.plot_success(mine, out / "success_rise_turn.png")
    print(sweep.format_table(summary))
    return 0
