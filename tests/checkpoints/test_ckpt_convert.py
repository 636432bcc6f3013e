"""Conversion openpi <-> LeRobot (bit-identical tensors and outputs), writing a model, the CLI."""

import json

import pytest
import torch
from ckpt_testing import LOAD_ARGS, norm_stats, outputs, tiny_model, write_lerobot
from safetensors import safe_open

from tau.checkpoints import LayoutError, convert, load_model, read_checkpoint, save_checkpoint
from tau.checkpoints.__main__ import main
from tau.checkpoints.keys import EMBED, EXPERT_LM_HEAD, LM_HEAD


def _tensors(directory) -> dict:
    with safe_open(str(directory / "model.safetensors"), framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118


def _same_tensors(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]) for k in a)


def test_openpi_lerobot_openpi_round_trip_is_bit_identical(openpi_dir, tmp_path):
    source, directory = openpi_dir
    lerobot = convert(directory, tmp_path / "lerobot", "openpi", "lerobot", vision_num_heads=2)
    back = convert(lerobot, tmp_path / "openpi_again", "lerobot", "openpi")  # the sidecar now states the heads
    original, round_trip = _tensors(directory), _tensors(back)
    assert _same_tensors(original, round_trip)
    assert {"model." + k for k in original} == set(_tensors(lerobot))
    assert json.loads((back / "config.json").read_text()) == json.loads((directory / "config.json").read_text())
    reference = outputs(source)
    for path in (directory, lerobot, back):
        model, report, info = load_model(path, **LOAD_ARGS)
        assert report.ok and info.norm_stats == norm_stats()
        assert all(torch.equal(got, want) for got, want in zip(outputs(model), reference)), path


def test_lerobot_openpi_lerobot_round_trip_keeps_bf16_bits(tmp_path, arch):
    source = tiny_model(arch, "lerobot")
    directory = write_lerobot(source, tmp_path / "lr", stats=norm_stats(), dtype=torch.bfloat16)
    openpi = convert(directory, tmp_path / "op", "lerobot", "openpi", vision_num_heads=2)
    back = convert(openpi, tmp_path / "lr2", "openpi", "lerobot")
    assert _same_tensors(_tensors(directory), _tensors(back))
    assert all(t.dtype == torch.bfloat16 for t in _tensors(openpi).values())
    a, _, info_a = load_model(directory, **LOAD_ARGS)
    b, _, info_b = load_model(back, **LOAD_ARGS)
    assert info_a.conventions == info_b.conventions and info_b.conventions.pad_state_in_prompt == (arch == "pi05")
    assert all(torch.equal(x, y) for x, y in zip(outputs(a), outputs(b)))
    lerobot_config = json.loads((back / "config.json").read_text())
    assert lerobot_config["type"] == arch and lerobot_config["n_obs_steps"] == 1  # LeRobot's own fields kept


def test_save_checkpoint_writes_loadable_openpi_and_lerobot_layouts(tmp_path, arch):
    source = tiny_model(arch)
    for layout in ("openpi", "lerobot"):
        out = save_checkpoint(source, tmp_path / layout, layout, norm_stats=norm_stats(), asset_id="robot")
        tensors = _tensors(out)
        prefix = "model." if layout == "lerobot" else ""
        assert prefix + LM_HEAD in tensors and prefix + EMBED not in tensors
        assert torch.equal(tensors[prefix + EXPERT_LM_HEAD], torch.zeros_like(tensors[prefix + EXPERT_LM_HEAD]))
        model, report, info = load_model(out, precision="float32", overrides={"tokenizer": "byte"})  # sidecar: heads
        assert report.ok and info.conventions.loss_over_padded_dims and info.norm_stats == norm_stats()
        assert all(torch.equal(x, y) for x, y in zip(outputs(model), outputs(source)))


@pytest.mark.parametrize("encoding", ["continuous", "none"])
def test_state_encodings_of_ours_have_no_openpi_equivalent(tmp_path, encoding):
    model = tiny_model("pi05", state_encoding=encoding, max_token_len=64)
    for layout in ("openpi", "lerobot"):
        with pytest.raises(LayoutError, match=f"state_encoding='{encoding}'"):
            save_checkpoint(model, tmp_path / layout, layout)
        assert not (tmp_path / layout).exists()


def test_existing_output_is_never_overwritten(openpi_dir, tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "mine.txt").write_text("keep")
    with pytest.raises(FileExistsError):
        convert(openpi_dir[1], tmp_path / "taken", "openpi", "lerobot", vision_num_heads=2)
    assert (tmp_path / "taken" / "mine.txt").read_text() == "keep"
    assert not list(tmp_path.glob(".taken.*"))  # no temporary left behind


def test_convert_refuses_a_source_that_does_not_load_strictly(openpi_dir, tmp_path):
    from safetensors.torch import load_file, save_file

    tensors = load_file(openpi_dir[1] / "model.safetensors")
    tensors.pop("action_out_proj.bias")
    save_file(tensors, openpi_dir[1] / "model.safetensors")
    with pytest.raises(Exception, match="action_out_proj.bias"):
        convert(openpi_dir[1], tmp_path / "out", "openpi", "lerobot", vision_num_heads=2)
    assert not (tmp_path / "out").exists()


def test_cli_convert_and_inspect(openpi_dir, tmp_path, capsys, arch):
    _, directory = openpi_dir
    out = tmp_path / "cli_lerobot"
    code = main(["convert", "--from", "openpi", "--to", "lerobot", "--vision-num-heads", "2", str(directory), str(out)])
    assert code == 0 and read_checkpoint(out).layout == "lerobot"
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "layout lerobot" in text and f"arch {arch}" in text and "F32 x" in text and "strict load: ok" in text
    assert "loss_over_padded_dims': True" in text and "observation.state: 8 dims" in text
    assert main(["inspect", "--json", "--vision-num-heads", "2", str(directory)]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["layout"] == "openpi" and summary["parts"]["file_only"]["tensors"] == 2
    assert summary["norm_stats"]["asset_id"] == "tiny_robot"
    assert main(["convert", "--from", "lerobot", "--to", "openpi", str(directory), str(tmp_path / "bad")]) == 1
    assert "LayoutError" in capsys.readouterr().err
