"""The ladder diagnostics' result files (`tau.sim.probe`, `tau.sim.perception`, `tau.sim.ladder`): every
<out>/<name>/<file> read back, the markdown table written atomically with the commands that made its rows,
and their two-verb command line (`python -m <prog> key=value ...` runs, `... table [out=DIR]` tabulates)."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path


def read_results(out: str | Path, file: str, hint: str) -> list[dict]:
    """Every <out>/*/<file>, sorted by name; FileNotFoundError naming `hint` (the command that writes them)."""
    results = [json.loads(p.read_text()) for p in sorted(Path(out).glob(f"*/{file}"))]
    if not results:
        raise FileNotFoundError(f"no {out}/*/{file}; run `{hint}` first")
    return results


def write_table(path: Path, md: list[str], results: list[dict]) -> str:
    """The table lines plus one line per result naming its command, commit and wall time -> `path`."""
    from tau.sim.evaluate import _atomic_write

    md = md + ["", "Commands:", ""]
    for r in results:
        prov = r["provenance"]
        md.append(f"- {r['name']}: `{prov['command']}` at {prov['git_commit'][:12]}, {prov['wall_s']} s")
    text = "\n".join(md) + "\n"
    _atomic_write(path, text)
    return text


def diagnostic_main(
    argv: list[str] | None, prog: str, config: type, table_config: type, run: Callable, table: Callable, uses_torch
) -> dict | None:
    """`table [out=DIR]` prints and writes the table; otherwise `run(config, command)`, one torch thread when
    `uses_torch(config)` (a shared 2-core machine)."""
    from tau.sim.cli import parse_kv
    from tau.sim.gl import use_headless_gl

    use_headless_gl()  # before mujoco's first import
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "table":
        print(table(parse_kv(table_config, argv[1:]).out))
        return None
    cfg = parse_kv(config, argv)
    if uses_torch(cfg):
        import torch

        torch.set_num_threads(1)
    return run(cfg, command=" ".join([f"python -m {prog}", *argv]))
