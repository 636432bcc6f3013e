"""The key table is the contract: the modules match it at every size, whatever transformers nests inside."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from ckpt_testing import norm_stats, outputs, tiny_config, tiny_model, write_openpi
from torch import nn

from tau.backbone import Pi05Config, build_model
from tau.backbone.vision import _siglip_transformer
from tau.checkpoints import KeyTableError, check_model_keys, key_table
from tau.checkpoints.keys import VISION

REPO = Path(__file__).resolve().parents[2]
TRANSFORMERS_4 = os.environ.get("TAU_TRANSFORMERS_4_PATH")  # a `pip install --target DIR transformers==4.53.2 ...`


@pytest.mark.parametrize("size", ["tiny", "small", "pi05", "pi0"])
def test_model_keys_equal_the_table(size):
    with torch.device("meta"):
        model = build_model(Pi05Config.from_size(size))
    check_model_keys(model)
    assert set(key_table(model.config)) == set(model.state_dict())


@pytest.mark.parametrize("arch", ["pi05", "pi0"])
def test_checkpoint_sizes_match_the_table(arch):
    check_model_keys(build_model(tiny_config(arch)))


def test_vision_names_are_openpi_s_literally():
    names = [k.removeprefix(VISION) for k in key_table(tiny_config()) if k.startswith(VISION)]
    layer = "encoder.layers.0."
    assert names == [
        "embeddings.patch_embedding.weight",
        "embeddings.patch_embedding.bias",
        "embeddings.position_embedding.weight",
        *[f"{layer}{n}.{p}" for n in ("layer_norm1", "layer_norm2") for p in ("weight", "bias")],
        *[f"{layer}self_attn.{n}_proj.{p}" for n in ("q", "k", "v", "out") for p in ("weight", "bias")],
        *[f"{layer}mlp.{n}.{p}" for n in ("fc1", "fc2") for p in ("weight", "bias")],
        "post_layernorm.weight",
        "post_layernorm.bias",
    ]
    assert VISION == "paligemma_with_expert.paligemma.model.vision_tower.vision_model."


def test_an_extra_nesting_level_is_a_key_table_error():
    """What transformers 4.x would give without the nesting normalization in vision.py."""
    model = build_model(tiny_config())

    class Outer(nn.Module):
        def __init__(self, inner):
            super().__init__()
            self.vision_model = inner

    tower = model.paligemma_with_expert.paligemma.model.vision_tower
    tower.vision_model = Outer(tower.vision_model)
    with pytest.raises(KeyTableError, match=r"vision_model\.vision_model"):
        check_model_keys(model)


def test_siglip_nesting_is_normalized_for_either_transformers_layout():
    class Transformer(nn.Module):  # 4.x's SiglipVisionTransformer / 5.x's SiglipVisionModel
        def __init__(self):
            super().__init__()
            self.embeddings, self.encoder, self.post_layernorm = nn.Identity(), nn.Identity(), nn.LayerNorm(2)

    class Model4(nn.Module):  # 4.x's SiglipVisionModel
        def __init__(self):
            super().__init__()
            self.vision_model = Transformer()

    flat, nested = Transformer(), Model4()
    assert _siglip_transformer(flat) is flat
    assert _siglip_transformer(nested) is nested.vision_model
    with pytest.raises(RuntimeError, match="nests SigLIP differently"):
        _siglip_transformer(nn.Linear(2, 2))


CHILD = """
import json, sys, torch
import transformers.utils.import_utils as iu
iu._kernels_available = False  # the venv's `kernels` needs a newer huggingface_hub than 4.53 allows
import transformers
sys.path.insert(0, sys.argv[3])
from ckpt_testing import LOAD_ARGS, outputs
from tau.checkpoints import load_model
model, report, _ = load_model(sys.argv[1], **LOAD_ARGS)
actions, loss = outputs(model)
json.dump({"version": transformers.__version__, "ok": report.ok, "actions": actions.tolist(), "loss": loss.tolist()},
          open(sys.argv[2], "w"))
"""


@pytest.mark.skipif(not TRANSFORMERS_4, reason="TAU_TRANSFORMERS_4_PATH unset (README: Tests, transformers 4.53)")
def test_transformers_4_53_loads_the_same_names_and_computes_the_same(tmp_path):
    source = tiny_model("pi05")
    directory = write_openpi(source, tmp_path / "ckpt", stats=norm_stats())
    out = tmp_path / "out.json"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([TRANSFORMERS_4, str(REPO)])}
    here = str(Path(__file__).parent)
    subprocess.run([sys.executable, "-c", CHILD, str(directory), str(out), here], env=env, check=True, timeout=600)
    got = json.loads(out.read_text())
    assert got["version"].startswith("4.53") and got["ok"]
    actions, loss = outputs(source)
    torch.testing.assert_close(torch.tensor(got["actions"]), actions, rtol=0, atol=1e-6)
    torch.testing.assert_close(torch.tensor(got["loss"]), loss, rtol=0, atol=1e-6)
