"""Train a preset with some window and training fields changed: the ablation runs of
docs/generalisation.md.

    python scripts/train_variant.py --data data/rect-1b --out runs/oc-hide50 \\
        --window '{"hide_share": 0.5}' --train '{"steps": 4000}'

The run folder is an ordinary ``cueball train`` run (its ``config.json`` records every field), so
``cueball evaluate --model runs/oc-hide50/model.safetensors ...`` scores it; ``--resume``
continues it.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from cueball.train import resolve, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="oc", choices=("oc", "fc"))
    ap.add_argument("--preset", default="cpu")
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--init", default=None, help="a checkpoint to start from")
    ap.add_argument("--window", default="{}", help="WindowConfig fields, as a JSON object")
    ap.add_argument("--train", default="{}", help="TrainConfig fields, as a JSON object")
    ap.add_argument("--resume", action="store_true")
    args = ap.parse_args()
    try:
        run = resolve(args.model, args.preset, args.data, init=args.init,
                      **json.loads(args.train))
        window = dataclasses.replace(run.window, **json.loads(args.window))
    except (TypeError, ValueError) as exc:  # bad JSON, an unknown field or a bad value
        raise SystemExit(f"train_variant: {exc}") from None
    shape = window.input_shape()  # the network follows the images it is given
    model = dataclasses.replace(run.model, in_channels=shape[1], image_px=shape[2],
                                horizon=window.horizon)
    run = dataclasses.replace(run, window=window, model=model)
    print(json.dumps(run.to_dict()["window"]))
    print(train(run, args.out, resume=args.resume))


if __name__ == "__main__":
    main()
