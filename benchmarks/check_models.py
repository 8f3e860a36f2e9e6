"""Every shipped model's card against a fresh evaluation of its folder: same seeds, same numbers.

    uv run python -m benchmarks.check_models                      # every folder in models/
    uv run python -m benchmarks.check_models models/swap_mimicd   # one
    uv run python -m benchmarks.check_models --record models/swap_bc

Each folder is evaluated again exactly as its card records it (seeds, EMD reference, planning
precision and compilation, threads), and every per-seed score is compared with the card's
(collision counts, threshold sweep and modes exactly, EMD to 1e-9). Bit-identical episodes need
a CPU of the kind the results were made on: bf16 planning differs between AMX and other CPUs,
and fp32 kernels differ between AVX-512 and AVX2 ones. So a card holds its own results (the
CPU kind that made it) and may hold the same command's results on other kinds (``other_cpus``):
each evaluation is compared with the results of its own kind. Where the card has none for this
kind, the line says so before its verdict; ``--record`` then writes this evaluation into the
card as this kind's results instead of comparing (a later run on this kind checks them).
Prints one line per model and exits 1 if any card does not hold.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from benchmarks.common import header
from mimicd.card_check import NoCardEvaluation, check_card
from mimicd.hardware import cpu_kind, describe
from mimicd.pretrained import is_pretrained


def main(argv: list[str]) -> int:
    record = "--record" in argv
    argv = [a for a in argv if a != "--record"]
    header()
    folders = [Path(a) for a in argv] or sorted(p for p in Path("models").iterdir() if p.is_dir())
    failed = 0
    here = cpu_kind(describe())
    for folder in folders:
        t0 = time.time()
        check = None
        if is_pretrained(folder):
            try:
                check = check_card(folder, echo=lambda _: None, record=record)
            except NoCardEvaluation:
                pass
        if check is None:
            print(f"{folder}: no pretrained policy with an evaluated card, skipped")
            continue
        made_on = cpu_kind(check.card_machine)
        if check.recorded:
            verdict = f"recorded in its card as the results of {here} (the card's own: {made_on})"
        else:
            diffs = check.differences
            verdict = "card holds" if not diffs else f"{len(diffs)} differences"
            if cpu_kind(check.compared_with) != here:
                verdict += f" (the card was made on {made_on} and has no results for {here})"
            elif here != made_on:
                verdict += f" (against the card's results for {here}; its own are {made_on}'s)"
        seconds = time.time() - t0
        print(f"{folder}: {len(check.seeds)} seeds re-evaluated in {seconds:.0f} s: {verdict}")
        for d in check.differences[:20]:
            print(f"  {d}")
        failed += bool(check.differences)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
