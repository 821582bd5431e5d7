"""``python -m tests.launch.sweep_main ARGS``: ``md-bench ARGS`` with the sweep options, wired or not.

Until ``md_bench.cli`` calls ``md_bench.launch.commands`` itself, this adds the sweep options and the
``status`` command to the lead's parser, exactly as the CLI will.
"""

import sys

import md_envs
from md_bench import cli
from md_bench.errors import UserError
from md_bench.launch import commands


def _wired(parser):
    run = _subparsers(parser).choices["run"]
    return any("--suite" in action.option_strings for action in run._actions)


def _subparsers(parser):
    return next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")


def main(argv):
    parser = cli._parser()
    if _wired(parser):
        return cli.main(argv)
    sub = _subparsers(parser)
    commands.add_sweep_arguments(sub.choices["run"])
    if "status" not in sub.choices:
        commands.register(sub)
    args = parser.parse_args(argv)
    try:
        if args.command == "run":
            flags = {"run.steps": args.steps, "run.device": args.device, "env.obs": args.obs}
            overrides = [f"{k}={v}" for k, v in flags.items() if v is not None] + list(args.set or [])
            if commands.is_sweep(args):
                return commands.run_sweep(args, overrides)
        return args.func(args)
    except (UserError, md_envs.UnknownEnvError) as error:
        print(f"md-bench: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
