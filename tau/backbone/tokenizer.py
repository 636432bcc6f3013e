"""π0.5 / π0 prompts: the task text and (π0.5) the discretized state as language.

Reference facts implemented here (openpi `src/openpi/models/tokenizer.py` `PaligemmaTokenizer.tokenize`;
github.com/Physical-Intelligence/openpi):
- The state is normalized first, then `digitize(state, linspace(-1, 1, 257)[:-1]) - 1`:
  256 bins, no clipping (below -1 gives -1, at or above 1 - 2/256 gives 255).
- Prompt `"Task: {text}, State: {' '.join(bins)};\\nAction: "`, text stripped with `_` and
  newlines replaced by spaces; BOS first; right-padded (pad id 0) to max_token_len; longer prompts
  are truncated with a warning, as the reference does.
- State width: openpi tokenizes before padding state to 32 dims, LeRobot pads first; the default
  here is openpi's (real width) and `Pi05Config.pad_state_in_prompt` selects LeRobot's.
- π0 (`style="pi0"`): the state is not in the prompt; the ids are `encode(text, add_bos=True)`
  followed by `encode("\\n")` (the newline tokenized on its own, "start of answer"), padded to 48.

With `Pi05Config.state_encoding="continuous"` (`style="task"`) the prompt is `"Task: {text};\\nAction: "`
and the state enters the prefix as a projected token instead (pi05.py).

The text tokenizer is an interface (`TextTokenizer`). `ByteTokenizer` needs no files (tiny/small);
`SentencePieceTokenizer` reads the PaliGemma SentencePiece model from a local file (openpi downloads
it from gs://big_vision/paligemma_tokenizer.model; here it is a user-provided path).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

NUM_STATE_BINS = 256
PROMPT_STYLES = ("pi05", "task", "pi0")


class TextTokenizer(Protocol):
    vocab_size: int
    pad_id: int

    def encode(self, text: str, add_bos: bool) -> list[int]: ...


class ByteTokenizer:
    """UTF-8 bytes shifted past three specials: pad 0, bos 1, eos 2, byte b -> b + 3."""

    pad_id, bos_id, eos_id = 0, 1, 2
    num_specials = 3
    vocab_size = 256 + num_specials

    def encode(self, text: str, add_bos: bool) -> list[int]:
        ids = [b + self.num_specials for b in text.encode("utf-8")]
        return [self.bos_id, *ids] if add_bos else ids

    def decode(self, ids: list[int]) -> str:
        data = bytes(i - self.num_specials for i in ids if i >= self.num_specials)
        return data.decode("utf-8", errors="replace")


class SentencePieceTokenizer:
    """The PaliGemma SentencePiece model from a local file.

    Padding uses id 0 whatever the model calls it: openpi pads its token list with `False` (= 0).
    """

    def __init__(self, path: str) -> None:
        import sentencepiece

        if not Path(path).is_file():
            raise FileNotFoundError(
                f"SentencePiece tokenizer file {path!r} does not exist (the PaliGemma tokenizer is "
                "paligemma_tokenizer.model, gs://big_vision/paligemma_tokenizer.model; nothing is downloaded)"
            )
        self.path = str(path)
        self._sp = sentencepiece.SentencePieceProcessor(model_file=self.path)
        self.vocab_size = self._sp.vocab_size()
        self.pad_id = 0
        if self._sp.bos_id() < 0:
            raise ValueError(f"SentencePiece model {path!r} has no BOS piece; the π0/π0.5 prompts start with BOS")

    def encode(self, text: str, add_bos: bool) -> list[int]:
        ids = self._sp.encode(text)
        return [self._sp.bos_id(), *ids] if add_bos else ids

    def decode(self, ids: list[int]) -> str:
        return self._sp.decode([int(i) for i in ids])


def discretize_state(state: np.ndarray | torch.Tensor) -> np.ndarray:
    """Bins (..., S) int64 in [-1, 255] of normalized state, exactly the reference numpy call."""
    values = state.detach().cpu().numpy() if isinstance(state, torch.Tensor) else np.asarray(state)
    bins = np.linspace(-1, 1, NUM_STATE_BINS + 1)[:-1]
    return np.digitize(values, bins=bins) - 1


def clean_task(text: str) -> str:
    return text.strip().replace("_", " ").replace("\n", " ")


def format_prompt(task: str, state_bins: np.ndarray | None) -> str:
    """The reference prompt; without bins (state_encoding="continuous") the task alone."""
    if state_bins is None:
        return f"Task: {clean_task(task)};\nAction: "
    state_str = " ".join(str(int(b)) for b in state_bins)
    return f"Task: {clean_task(task)}, State: {state_str};\nAction: "


class PromptTokenizer:
    """`encode_prompts(tasks, state) -> (tokens (B, L) long, masks (B, L) bool)` with L = max_token_len.

    style: "pi05" (task and state bins, the π0.5 reference), "task" (task only, π0.5 layout; τ's
    continuous state), "pi0" (the π0 reference: task ids then the newline's ids).
    """

    def __init__(
        self,
        text_tokenizer: TextTokenizer,
        max_token_len: int,
        pad_state_to: int | None = None,
        style: str = "pi05",
    ) -> None:
        if style not in PROMPT_STYLES:
            raise ValueError(f"prompt style {style!r}; expected one of {PROMPT_STYLES}")
        self.text_tokenizer = text_tokenizer
        self.max_token_len = max_token_len
        self.pad_state_to = pad_state_to
        self.style = style

    @property
    def state_in_prompt(self) -> bool:
        return self.style == "pi05"

    @property
    def vocab_size(self) -> int:
        return self.text_tokenizer.vocab_size

    def encode_prompts(self, tasks: list[str], state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if state.ndim != 2 or state.shape[0] != len(tasks):
            raise ValueError(f"state must be (B, S) with B = len(tasks) = {len(tasks)}, got {tuple(state.shape)}")
        bins = (
            discretize_state(self._padded(state)) if self.state_in_prompt else [None] * len(tasks)
        )  # (B, S) or B x None
        rows = [self._encode_one(task, row) for task, row in zip(tasks, bins)]
        tokens = torch.tensor([ids for ids, _ in rows], dtype=torch.long, device=state.device)
        masks = torch.tensor([mask for _, mask in rows], dtype=torch.bool, device=state.device)
        return tokens, masks  # (B, L), (B, L)

    def _padded(self, state: torch.Tensor) -> torch.Tensor:
        if self.pad_state_to is None or state.shape[1] >= self.pad_state_to:
            return state
        return torch.nn.functional.pad(state, (0, self.pad_state_to - state.shape[1]))

    def _prompt_ids(self, task: str, state_bins: np.ndarray | None) -> list[int]:
        if self.style == "pi0":
            text = self.text_tokenizer
            return text.encode(clean_task(task), add_bos=True) + text.encode("\n", add_bos=False)
        return self.text_tokenizer.encode(format_prompt(task, state_bins), add_bos=True)

    def _encode_one(self, task: str, state_bins: np.ndarray | None) -> tuple[list[int], list[bool]]:
        ids = self._prompt_ids(task, state_bins)
        if len(ids) > self.max_token_len:
            warnings.warn(
                f"prompt of {len(ids)} tokens truncated to max_token_len={self.max_token_len}: {task!r}", stacklevel=3
            )
            ids = ids[: self.max_token_len]
        n_pad = self.max_token_len - len(ids)
        return ids + [self.text_tokenizer.pad_id] * n_pad, [True] * len(ids) + [False] * n_pad
