"""How much a trained navigator's choices rest on the words, decision by decision.

    python benchmarks/word_use.py --navigator NAV --run RUN [--holdout 100] [--threads 1] [--json]

On the last ``--holdout`` episodes of a ``trajwp train ten`` run's expert cache (``RUN/cache/expert``;
training episodes of ``RUN`` itself, held out only for a navigator trained on another cache or by
``navigator_fit.py``), it prints the mean log-ratio log p(teacher's slot | own instruction) - log
p(teacher's slot | another episode's instruction), the node features rematched for it, at the first
decisions (where the turn words decide), at the later ones, and where the teacher STOPs. A navigator
that reads the words through its episode scores well above 0 at every index; one that reads only the
first turn word scores above 0 at the first decisions alone. The closed-loop counterpart is `eval nav`
on a dataset with swapped instructions (README).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch

from navigator_fit import cached_episodes, word_use
from trajwp.nav.navigator_checkpoint import load_bundle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--navigator", type=Path, required=True, help="a trained navigator (run or stage folder)")
    parser.add_argument("--run", type=Path, required=True, help="a 'trajwp train ten' run folder with its cache")
    parser.add_argument("--holdout", type=int, default=100, help="the cache's last episodes scored")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    bundle = load_bundle(args.navigator)
    episodes = cached_episodes(args.run, "all", bundle.twp.config.encoder.hidden)[-args.holdout :]
    items = [x for _, decisions in episodes for x in decisions]
    scores = {k: round(v, 3) for k, v in word_use(bundle.ten, items, bundle.agent_config).items()}
    if args.json:
        print(json.dumps({"navigator": str(args.navigator), "decisions": len(items), **scores}))
        return
    print(f"{args.navigator} on {len(items)} decisions of {len(episodes)} episodes ({args.run}):")
    for name, value in scores.items():
        print(f"  {name}: {value}")


if __name__ == "__main__":
    main()
