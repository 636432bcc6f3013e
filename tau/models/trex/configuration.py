"""Configuration of T-Rex† (T-Rex adapted onto π0.5 and two vision-based tactile maps)."""

from __future__ import annotations

from dataclasses import dataclass

from tau.models.forcevla.configuration import check_choice, check_positive
from tau.models.forcevla.pseudo_wrench import TORSION_ABOUT
from tau.models.pi05 import Pi05ModelConfig

TOKENIZERS = ("linear", "vqvae")
EXPERT_INITS = ("copy", "random")
TACTILE_FLOW_SOURCES = ("rollout", "interpolant")


@dataclass
class TRexConfig(Pi05ModelConfig):
    """Args (plus those of `Pi05ModelConfig`: backbone, cameras, num_steps = the Euler steps of both
    experts together, paper: 10):
    tokenizer: the tactile-window tokenizer. "linear" (default): Linear(window * 6 -> W) per finger,
        trained with the policy. "vqvae": T-Rex's frozen temporal VQ-VAE, trained beforehand on the
        data set's pseudo-wrench windows (`python -m tau.models.trex.vqvae`) and loaded from
        `vqvae_path`. Linear is the default because VQ-VAE pretraining is a separate step that
        train.py does not run, and a tokenizer must not silently stay random.
    vqvae_path: safetensors file written by `tau.models.trex.vqvae` (tokenizer=vqvae only).
    window: tactile-window length in frames (paper: 16). The τ sample has the current frame only
        (1, the default); longer windows need `tactile_history` (B, window, S, C, R, R) in the batch
        (S, C = `tau.sensors.NUM_SENSORS`, `NUM_CHANNELS`).
    deformation_channels: channels of the deformation maps before the token MLP (paper: 128).
    expert_init: the tactile expert stream starts as a "copy" of the action expert (default, ours:
        with pretrained π0.5 it starts from a trained expert) or "random" (fresh Gemma init).
    cascade_split: t where the tactile expert takes over (paper: 0.4): the action expert
        integrates t from 1 to 0.4, the tactile expert from 0.4 to 0.
    tactile_flow_source: how the tactile expert's training points for t in [0, 0.4] are made.
        "rollout" (default, the paper's "no-grad partial rollout"): the action expert integrates
        the training noise from t = 1 to 0.4 without gradient, and the tactile expert learns the
        straight flow from that point x̂(0.4) to the data. "interpolant": the ordinary
        x_t = t noise + (1 - t) a for t in [0, 0.4].
    tactile_loss_weight: weight of the tactile-expert flow loss (paper: the two losses are summed).
    tactile_dropout: probability that a sample's tactile inputs are zeroed in training (paper: 0.1).
    flare: the future-visual "flare" term (default off, so a comparison with τ isolates the JEPA
        branch). flare_weight: its weight (paper: 0.5). flare_tokens: learned future tokens in the
        action block whose outputs predict the pooled vision features of the future view
        `flare_view` at the offset index `flare_offset_index` of the batch's future frames.
    torsion_about: point of the pseudo-wrench's torsion ("cop" | "center").
    """

    action_heads = ("flow",)  # it samples its own flow (its own verbs): no action_head=regression
    object_aux_capable = False  # its own compute_loss: no object_aux term

    tokenizer: str = "linear"
    vqvae_path: str | None = None
    window: int = 1
    deformation_channels: int = 128
    expert_init: str = "copy"
    cascade_split: float = 0.4
    tactile_flow_source: str = "rollout"
    tactile_loss_weight: float = 1.0
    tactile_dropout: float = 0.1
    flare: bool = False
    flare_weight: float = 0.5
    flare_tokens: int = 1
    flare_view: str = "wrist"
    flare_offset_index: int = -1
    torsion_about: str = "cop"

    def __post_init__(self) -> None:
        super().__post_init__()
        check_choice("trex.tokenizer", self.tokenizer, TOKENIZERS)
        check_choice("trex.expert_init", self.expert_init, EXPERT_INITS)
        check_choice("trex.tactile_flow_source", self.tactile_flow_source, TACTILE_FLOW_SOURCES)
        check_choice("trex.torsion_about", self.torsion_about, TORSION_ABOUT)
        check_positive(
            "trex",
            window=self.window,
            deformation_channels=self.deformation_channels,
            flare_tokens=self.flare_tokens,
        )
        if self.tokenizer == "vqvae" and not self.vqvae_path:
            raise ValueError("trex.tokenizer=vqvae needs vqvae_path (train it with python -m tau.models.trex.vqvae)")
        if not 0 < self.cascade_split < 1:
            raise ValueError(f"trex.cascade_split={self.cascade_split}: expected a value in (0, 1)")
        steps = self.cascade_split * self.num_steps
        if abs(steps - round(steps)) > 1e-6:
            raise ValueError(
                f"trex.cascade_split={self.cascade_split} x num_steps={self.num_steps} must be a whole number of "
                "Euler steps (the split must fall on the Euler grid)"
            )
        if not 0 <= self.tactile_dropout < 1:
            raise ValueError(f"trex.tactile_dropout={self.tactile_dropout}: expected a value in [0, 1)")
        if self.tactile_loss_weight < 0 or self.flare_weight < 0:
            raise ValueError("trex.tactile_loss_weight and trex.flare_weight must be >= 0")

    @property
    def action_expert_steps(self) -> int:
        """Euler steps of the action expert (t from 1 down to cascade_split)."""
        return self.num_steps - round(self.cascade_split * self.num_steps)
