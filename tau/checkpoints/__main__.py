"""python -m tau.checkpoints convert --from openpi|lerobot|tau --to openpi|lerobot|tau IN OUT
python -m tau.checkpoints inspect DIR [--json]"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

from tau.checkpoints.errors import CheckpointError, NormStatsError
from tau.checkpoints.inspect import format_summary, summarize
from tau.checkpoints.layouts import LAYOUTS
from tau.checkpoints.save import convert


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tau.checkpoints", description="π0.5 / π0 checkpoint tools")
    sub = parser.add_subparsers(dest="command", required=True)
    conv = sub.add_parser("convert", help="rewrite a checkpoint in another layout (tensors bit for bit)")
    conv.add_argument("--from", dest="src", choices=sorted(LAYOUTS), required=True)
    conv.add_argument("--to", dest="dst", choices=sorted(LAYOUTS), required=True)
    conv.add_argument("--asset-id", default=None, help="openpi assets/<id> to carry (when there are several)")
    conv.add_argument("--vision-num-heads", type=int, default=None, help="only for vision towers other than So400m")
    conv.add_argument("input")
    conv.add_argument("output", help="a new directory (never overwritten)")
    insp = sub.add_parser("inspect", help="layout, sizes, dtypes and conventions")
    insp.add_argument("dir")
    insp.add_argument("--json", action="store_true")
    insp.add_argument("--asset-id", default=None)
    insp.add_argument("--vision-num-heads", type=int, default=None)
    args = parser.parse_args(argv)
    try:
        if args.command == "convert":
            out = convert(
                args.input,
                args.output,
                args.src,
                args.dst,
                asset_id=args.asset_id,
                vision_num_heads=args.vision_num_heads,
            )
            print(f"wrote {out} ({args.dst} layout) from {args.input} ({args.src})")
        else:
            summary = summarize(args.dir, asset_id=args.asset_id, vision_num_heads=args.vision_num_heads)
            print(json.dumps(summary, indent=2) if args.json else format_summary(summary))
    except (CheckpointError, NormStatsError, FileExistsError) as err:
        print(f"error: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
