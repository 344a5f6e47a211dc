"""How close each distractor suite's bundled initial states are to the nominal ones.

    python experiments/libero_pairing.py --output=experiments/results/libero/pairing.json

For every ``libero_object`` task and its matched task in each distractor suite of the
protocol, the distance of every shared object between bundled state i of the two suites
(``byovla_jax.libero.pairing``); prints and writes the per-suite summary. Makes two
environments per task (about 5 minutes on 2 cores).
"""

from __future__ import annotations

import json
import pathlib

from absl import flags
from tqdm.auto import tqdm

from byovla_jax.libero import pairing, protocol
from byovla_jax.libero.env import LiberoEnv
from byovla_jax.libero.suites import matching_task, task_spec
from byovla_jax.runs import cli

_OUTPUT = flags.DEFINE_string("output", None, "JSON file of the summary (optional)")


def main(argv):
    del argv
    report = {}
    for condition in protocol.CONDITIONS[1:]:
        suite = protocol.CONDITION_SUITES[condition]
        offsets = []
        for task in tqdm(range(protocol.NUM_TASKS), desc=condition):
            a = LiberoEnv(task_spec(protocol.SUITE, task), image_size=32)
            b = LiberoEnv(
                task_spec(suite, matching_task(protocol.SUITE, task, suite)), image_size=32
            )
            offsets.append(pairing.state_offsets(a, b))
            a.close()
            b.close()
        report[condition] = pairing.summary(offsets)
        print(condition, json.dumps(report[condition]))
    if _OUTPUT.value:
        path = pathlib.Path(_OUTPUT.value)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    cli.run(main)
