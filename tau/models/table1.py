"""The rows of the τ paper's Table 1: one entry per model, for the closed-loop study to read.

Each row names the experiment that trains it (`python train.py experiment=<name> ...`, a file in
conf/experiment/), the overrides that make the row, and the paper's stage-wise success rates (%)
per task (Grasp/Align/Insertion for the insertion tasks, Pick/Contact/Stamp|Wipe for the others;
"Avg." = the mean of the final-stage rates).
"""

from __future__ import annotations

from dataclasses import dataclass

TASKS = ("plug_insertion", "usb_insertion", "stamp_press", "whiteboard_erasing")


@dataclass(frozen=True)
class Row:
    label: str  # as printed in the paper
    experiment: str  # conf/experiment/<experiment>.yaml
    overrides: tuple[str, ...]  # train.py overrides that make the row
    paper: dict[str, tuple[int, int, int]]  # task -> stage success rates (%), paper Table 1
    paper_avg: float

    def __post_init__(self) -> None:
        finals = [self.paper[t][2] for t in TASKS]
        if abs(sum(finals) / len(finals) - self.paper_avg) > 1e-6:
            raise ValueError(f"{self.label}: Avg. {self.paper_avg} is not the mean of the final stages {finals}")


def _row(label, experiment, paper, avg):
    return Row(label, experiment, (f"experiment={experiment}",), dict(zip(TASKS, paper)), avg)


# Paper Table 1 (success rates over 20 trials per task).
TABLE1: dict[str, Row] = {
    "pi0": _row("π0", "pi0", [(100, 25, 0), (100, 25, 15), (100, 65, 30), (100, 100, 35)], 20.00),
    "pi05": _row("π0.5", "tau_wrist_no_tactile", [(100, 50, 20), (100, 35, 20), (100, 70, 35), (100, 100, 40)], 28.75),
    "forcevla": _row("ForceVLA†", "forcevla", [(100, 85, 0), (100, 45, 5), (100, 100, 70), (100, 100, 45)], 30.00),
    "forceflow": _row("ForceFlow†", "forceflow", [(90, 40, 0), (85, 30, 0), (90, 60, 45), (95, 95, 50)], 23.75),
    "trex": _row("T-Rex†", "trex", [(100, 30, 30), (95, 30, 30), (100, 70, 35), (100, 100, 30)], 31.25),
    "tau_wrist": _row(
        "τ-Wrist^Sup.", "tau_wrist", [(100, 75, 60), (100, 50, 40), (100, 100, 90), (100, 100, 95)], 71.25
    ),
    "tau_front": _row(
        "τ-Front^Sup.", "tau_front", [(100, 80, 65), (100, 70, 50), (100, 100, 75), (100, 100, 85)], 68.75
    ),
    "tau_dual": _row(
        "τ-DualView^Sup.", "tau_dual", [(100, 70, 55), (100, 50, 35), (100, 100, 65), (100, 100, 75)], 57.50
    ),
}
