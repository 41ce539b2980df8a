"""How the `rules` annotator compares with the synthetic scene script's ground truth.

    .venv/bin/python bench/annotation_agreement.py [--sequences 40] [--seed 3]

Generates a synthetic validation split, converts it with the rules annotator, and prints
(1) the share of clips whose ground-truth intent is consistent with the rule meta-actions
(the validator would keep it), per ground-truth intent, and (2) the confusion matrix of rule
intents (columns) against ground-truth intents (rows). Rules see kinematics only, so the
complex, context-dependent intents (yielding, following, overtaking, avoiding an obstacle) are
where they must fall short: that is the honest baseline a VLM or the planner has to beat.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from silog.annotate.intents import contradiction  # noqa: E402
from silog.annotate.meta_actions import KinematicFacts, MetaActions  # noqa: E402
from silog.converters.wod.convert import ConvertOptions, convert_wod  # noqa: E402
from silog.log_reader import iter_raw_messages  # noqa: E402
from silog.logformat import topics  # noqa: E402
from silog.logformat.taxonomy import INTENTS  # noqa: E402
from silog.schema_decoder import SchemaDecoder  # noqa: E402
from silog.synth import SynthConfig, generate_wod_split  # noqa: E402

SHORT = {name: str(index) for index, name in enumerate(INTENTS)}  # columns: taxonomy index


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequences", type=int, default=40)
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        summary = generate_wod_split(
            SynthConfig(out_dir=work / "wod", split="val", sequences=args.sequences, seed=args.seed)
        )
        truth = {}
        for line in summary.ground_truth_path.read_text().splitlines():
            record = json.loads(line)
            truth[record["frame_name"]] = record["intent"]
        report = convert_wod([work / "wod"], ConvertOptions(out_dir=work / "logs"))
        decoder = SchemaDecoder()
        confusion: dict[str, Counter[str]] = defaultdict(Counter)
        consistent: dict[str, list[bool]] = defaultdict(list)
        for log in report.logs:
            for schema, _, message in iter_raw_messages(log, topics=[topics.LABEL_CLIP]):
                label = decoder.decode(schema.name, schema.data.decode(), message.data)
                gt = truth[label.frame_name]
                confusion[gt][label.intent] += 1
                facts = KinematicFacts(0, 0, 0, 0, 0, 0, 0, None)  # unused by the validator
                actions = MetaActions(label.lon_action, label.lat_action, facts)
                consistent[gt].append(contradiction(gt, actions) is None)

    clips = sum(sum(c.values()) for c in confusion.values())
    agree = sum(confusion[i][i] for i in confusion)
    kept = sum(sum(v) for v in consistent.values())
    print(
        f"{args.sequences} sequences, {clips} clips; rule intent = ground truth on "
        f"{agree} ({agree / clips:.0%}); ground truth consistent with the rule meta-actions on "
        f"{kept} ({kept / clips:.0%})\n"
    )
    print("| ground truth | clips | rules agree | GT consistent with meta-actions |")
    print("|---|---|---|---|")
    for intent in INTENTS:
        if intent in confusion:
            n = sum(confusion[intent].values())
            print(
                f"| {intent} | {n} | {confusion[intent][intent] / n:.0%} | "
                f"{sum(consistent[intent]) / n:.0%} |"
            )
    columns = [i for i in INTENTS if any(confusion[r][i] for r in confusion)]
    print("\nconfusion (rows: ground truth, columns: rules, by taxonomy index)\n")
    print("| GT \\ rules | " + " | ".join(SHORT[c] for c in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for intent in INTENTS:
        if intent in confusion:
            cells = [str(confusion[intent][c] or "") for c in columns]
            print(f"| {intent} | " + " | ".join(cells) + " |")
    print("\ncolumn keys: " + ", ".join(f"{SHORT[c]}={c}" for c in columns))


if __name__ == "__main__":
    main()
