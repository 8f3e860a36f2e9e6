"""Every shipped model's card against a fresh evaluation of its folder: same seeds, same numbers.

    uv run python -m benchmarks.check_models                      # every folder in models/
    uv run python -m benchmarks.check_models models/swap_mimicd   # one

Each folder is evaluated again exactly as its card records it (seeds, EMD reference, planning
precision and compilation, threads), and every per-seed score is compared with the card's:
collision counts, threshold sweep and modes exactly, EMD to 1e-9. Bit-identical episodes need a
machine of the kind the card names: bf16 planning differs between AMX and other CPUs, and fp32
kernels differ between AVX-512 and AVX2 ones. Where this CPU is not the card's, each line says so
before its verdict. Prints one line per model and exits 1 if any card does not hold.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from benchmarks.common import header
from mimicd.hardware import describe
from mimicd.pretrained import card_evaluation, check_card, is_pretrained


def cpu_kind(machine: str) -> str:
    """The CPU part of a :func:`mimicd.hardware.describe` line: name, vector flags, native bf16
    (what decides whether two machines give bit-identical episodes), without cores and threads."""
    return machine.split("), ", 1)[0] + ")" if "), " in machine else machine


def main(argv: list[str]) -> int:
    header()
    folders = [Path(a) for a in argv] or sorted(p for p in Path("models").iterdir() if p.is_dir())
    failed = 0
    for folder in folders:
        card = card_evaluation(folder) if is_pretrained(folder) else None
        if card is None:
            print(f"{folder}: no pretrained policy with an evaluated card, skipped")
            continue
        made_on, here = cpu_kind(card.get("machine", "an unrecorded CPU")), cpu_kind(describe())
        t0 = time.time()
        diffs = check_card(folder, echo=lambda _: None)
        verdict = "card holds" if not diffs else f"{len(diffs)} differences"
        if made_on != here:
            verdict += f" (the card was made on {made_on}; this is {here})"
        seeds = len(card["results"])
        print(f"{folder}: {seeds} seeds re-evaluated in {time.time() - t0:.0f} s: {verdict}")
        for d in diffs[:20]:
            print(f"  {d}")
        failed += bool(diffs)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
