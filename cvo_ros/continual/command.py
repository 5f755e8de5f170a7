"""``cvo continual``: the continual-learning experiment, and ``cvo continual compare``."""

from __future__ import annotations

import argparse

STRATEGY_NAMES = ("naive", "ewc", "lwf", "replay", "derpp", "joint")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", metavar="CONFIG", help="experiment YAML (or the word 'compare')")
    parser.add_argument("dirs", nargs="*", metavar="DIR", help="with 'compare': run folders holding results.json")
    parser.add_argument("--out", help="output folder (required for a run; for compare, default: print only)")
    parser.add_argument("--strategy", choices=STRATEGY_NAMES, help="override the configuration's strategy")
    parser.add_argument("--memory", type=float,
                        help="replay / DER++ memory: a count, or a fraction (< 1) of an apartment")
    action = parser.add_mutually_exclusive_group()
    action.add_argument("--action", nargs="?", const="embedding", choices=("channel", "embedding"),
                        help="give the model the action (default kind: embedding, the paper's)")
    action.add_argument("--no-action", dest="action", action="store_const", const="none",
                        help="no action input")
    parser.add_argument("--data", help="override the data set folder")
    parser.add_argument("--seed", type=int, help="override train.seed (initial weights, batch order): a repeat")
    parser.add_argument("--cache", help="cache folder for stores and scratch losses (default: OUT/../.cache)")
    parser.add_argument("--suite", action="store_true",
                        help="run the paper's whole set (every strategy, replay sizes, joint; with and without "
                             "action unless --action / --no-action picks one) into OUT/<run>, then compare")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args) -> int:
    """Run a continual-learning experiment: results.json, PNG plots and markdown tables.

    cvo continual CONFIG --out DIR [--strategy NAME] [--memory N] [--action [KIND] | --no-action]
    cvo continual CONFIG --out DIR --suite [--action [KIND] | --no-action]
    cvo continual compare DIR... [--out DIR]      (a DIR may be a --suite folder)

    A run learns the configuration's apartments in sequence with one strategy (naive, ewc,
    lwf, replay, derpp) or trains jointly on all of them (joint), evaluates every test split
    after every experience, trains scratch models per apartment (cached for FWT), and writes
    DIR/results.json, DIR/table.md and DIR/*.png. 'compare' puts several runs side by side:
    the paper's performance and continual-metrics tables (compare.md) and loss against
    training time (PNG).
    """
    import logging
    import sys
    from pathlib import Path

    from ..config import load_config, with_overrides
    from ..errors import ConfigError

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", stream=sys.stderr)
    if args.config == "compare":
        from .experiment import find_results, load_results
        from .plots import plot_compare
        from .report import compare_report

        if not args.dirs:
            raise ConfigError("compare: name at least one run folder")
        runs = [load_results(f) for f in find_results(args.dirs)]
        text = compare_report(runs)
        print(text)
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            (out / "compare.md").write_text(text)
            if not args.no_plots:
                plot_compare(runs, out)
        return 0
    if args.dirs:
        raise ConfigError(f"unexpected arguments {args.dirs} (only 'compare' takes folders)")
    if not args.out:
        raise ConfigError("--out DIR is required")
    config = load_config(args.config)
    strategy = {}
    if args.strategy:
        strategy["name"] = args.strategy
    if args.memory is not None:
        strategy["memory"] = args.memory
    config = with_overrides(config, strategy=strategy,
                            model={"action": args.action} if args.action else {},
                            data={"path": args.data} if args.data else {},
                            train={"seed": args.seed} if args.seed is not None else {})
    if config.strategy.name in ("replay", "derpp") and not config.strategy.memory:
        raise ConfigError(f"strategy {config.strategy.name} needs a memory size (strategy.memory or --memory)")

    from .experiment import run_experiment, run_suite
    from .report import compare_report, performance_table

    if args.suite:
        actions = (args.action,) if args.action else ("none", "embedding")
        runs = run_suite(config, args.out, actions=actions, cache_dir=args.cache, progress=not args.quiet,
                         plots=not args.no_plots)
        print(compare_report(runs))
        print(f"wrote {Path(args.out) / 'compare.md'}")
        return 0

    results = run_experiment(config, args.out, cache_dir=args.cache, progress=not args.quiet,
                             plots=not args.no_plots)
    print(performance_table([results]))
    print(f"wrote {Path(args.out) / 'results.json'}")
    return 0


COMMANDS = {"continual": (add_arguments, run)}
