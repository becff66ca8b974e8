"""`python -m trail.tasks.expert_report [--episodes 50]`: scripted-expert success per task (docs/tasks.md)."""

from __future__ import annotations

import argparse

from trail.tasks.experts import evaluate_expert
from trail.tasks.registry import names


def main() -> None:
    """Print the expert table of docs/tasks.md in Markdown."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--tasks", nargs="*", default=names())
    parser.add_argument("--distractors", type=int, default=None, help="run every task with this many distractors")
    args = parser.parse_args()
    variant = {} if args.distractors is None else {"distractors": args.distractors}
    print("| task | success | mean return / 200 | first success step | failed seeds |")
    print("|---|---|---|---|---|")
    for name in args.tasks:
        r = evaluate_expert(name, args.episodes, **variant)
        label = name + "".join(f" {k}={v}" for k, v in variant.items())
        print(
            f"| `{label}` | {r.successes}/{r.episodes} ({r.success_rate:.0%}) | {r.mean_return / 200:.2f} | "
            f"{r.mean_first_success:.0f} | {', '.join(map(str, r.failed_seeds)) or '-'} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
