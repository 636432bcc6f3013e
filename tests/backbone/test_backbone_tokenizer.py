"""State-as-language prompts: reference binning on edge values, prompt format, padding."""

import numpy as np
import pytest
import torch

from tau.backbone.tokenizer import ByteTokenizer, PromptTokenizer, discretize_state, format_prompt


def test_discretize_edges_match_reference_binning():
    state = np.array([-1.0, 0.99, 1.0, -1.5, 2.0, 0.0, -1.0 + 1e-7, 1.0 - 2 / 256])
    bins = discretize_state(state)
    assert bins.tolist() == [0, 254, 255, -1, 255, 128, 0, 255]
    reference = np.digitize(state, bins=np.linspace(-1, 1, 256 + 1)[:-1]) - 1
    np.testing.assert_array_equal(bins, reference)


def test_discretize_float32_tensor_matches_numpy():
    state = torch.linspace(-1.2, 1.2, 1001, dtype=torch.float32)
    reference = np.digitize(state.numpy(), bins=np.linspace(-1, 1, 257)[:-1]) - 1
    np.testing.assert_array_equal(discretize_state(state), reference)


def test_prompt_format_cleans_text():
    prompt = format_prompt("  pick_up the\ncup ", np.array([0, 128, 255]))
    assert prompt == "Task: pick up the cup, State: 0 128 255;\nAction: "


def test_encode_prompts_bos_right_padding_and_masks():
    tok = PromptTokenizer(ByteTokenizer(), max_token_len=64)
    tokens, masks = tok.encode_prompts(["open", "close it"], torch.tensor([[-1.0, 1.0], [0.0, 0.5]]))
    assert tokens.shape == masks.shape == (2, 64) and tokens.dtype == torch.long and masks.dtype == torch.bool
    n0 = int(masks[0].sum())
    assert tokens[0, 0] == ByteTokenizer.bos_id
    assert ByteTokenizer().decode(tokens[0, :n0].tolist()) == "Task: open, State: 0 255;\nAction: "
    assert masks[0, :n0].all() and not masks[0, n0:].any() and (tokens[0, n0:] == ByteTokenizer.pad_id).all()


def test_pad_state_in_prompt_adds_middle_bins():
    tok = PromptTokenizer(ByteTokenizer(), max_token_len=128, pad_state_to=4)
    tokens, masks = tok.encode_prompts(["x"], torch.tensor([[1.0, -1.0]]))
    text = ByteTokenizer().decode(tokens[0, : int(masks[0].sum())].tolist())
    assert text == "Task: x, State: 255 0 128 128;\nAction: "


def test_long_prompt_truncates_with_warning():
    tok = PromptTokenizer(ByteTokenizer(), max_token_len=16)
    with pytest.warns(UserWarning, match="truncated"):
        tokens, masks = tok.encode_prompts(["a very long instruction"], torch.zeros(1, 8))
    assert tokens.shape == (1, 16) and masks.all()


def test_state_batch_mismatch_raises():
    tok = PromptTokenizer(ByteTokenizer(), max_token_len=16)
    with pytest.raises(ValueError, match="len\\(tasks\\) = 2"):
        tok.encode_prompts(["a", "b"], torch.zeros(3, 8))


def test_continuous_state_encoding_leaves_the_state_out_of_the_prompt():
    assert format_prompt("pick_up", None) == "Task: pick up;\nAction: "
    tok = PromptTokenizer(ByteTokenizer(), max_token_len=32, style="task")
    tokens, masks = tok.encode_prompts(["open", "open"], torch.tensor([[-1.0, 1.0], [0.0, 0.5]]))
    assert torch.equal(tokens[0], tokens[1])
    assert ByteTokenizer().decode(tokens[0, : int(masks[0].sum())].tolist()) == "Task: open;\nAction: "


# ----------------------------------------------------------------------------- SentencePiece (PaliGemma's kind)
@pytest.fixture(scope="module")
def sentencepiece_file(tmp_path_factory):
    """A tiny SentencePiece model trained here, with PaliGemma's special ids (pad 0, eos 1, bos 2, unk 3)
    and no text normalization, so ids decode back to the exact prompt."""
    import sentencepiece

    texts = [
        format_prompt(t, np.arange(i, i + 8) % 256) for i, t in enumerate(["pick up the cup", "open the drawer"] * 40)
    ]
    texts += [" ".join(str(n) for n in range(k, 256, 7)) for k in range(7)]
    prefix = tmp_path_factory.mktemp("sp") / "tiny_paligemma"
    sentencepiece.SentencePieceTrainer.train(
        sentence_iterator=iter(texts),
        model_prefix=str(prefix),
        vocab_size=120,
        model_type="bpe",
        pad_id=0,
        eos_id=1,
        bos_id=2,
        unk_id=3,
        normalization_rule_name="identity",
        remove_extra_whitespaces=False,
        add_dummy_prefix=False,
        character_coverage=1.0,
        hard_vocab_limit=False,
        minloglevel=2,
    )
    return f"{prefix}.model"


def test_sentencepiece_prompt_is_the_exact_pi05_text(sentencepiece_file):
    import sentencepiece

    from tau.backbone.tokenizer import SentencePieceTokenizer

    sp = SentencePieceTokenizer(sentencepiece_file)
    raw = sentencepiece.SentencePieceProcessor(model_file=sentencepiece_file)
    tok = PromptTokenizer(sp, max_token_len=200)
    tokens, masks = tok.encode_prompts(["  pick_up the\ncup "], torch.tensor([[-1.0, 0.0, 0.99]]))
    ids = tokens[0, : int(masks[0].sum())].tolist()
    prompt = "Task: pick up the cup, State: 0 128 254;\nAction: "
    assert ids[0] == raw.bos_id() == 2 and ids[1:] == raw.encode(prompt)
    assert raw.decode(ids[1:]) == prompt
    assert tokens.shape == (1, 200) and (tokens[0, len(ids) :] == 0).all() and not masks[0, len(ids) :].any()


def test_sentencepiece_pi0_prompt_tokenizes_the_newline_apart(sentencepiece_file):
    import sentencepiece

    from tau.backbone.tokenizer import SentencePieceTokenizer

    raw = sentencepiece.SentencePieceProcessor(model_file=sentencepiece_file)
    tok = PromptTokenizer(SentencePieceTokenizer(sentencepiece_file), max_token_len=48, style="pi0")
    tokens, masks = tok.encode_prompts(["open_the drawer"], torch.zeros(1, 8))
    n = int(masks[0].sum())
    assert tokens[0, :n].tolist() == [2, *raw.encode("open the drawer"), *raw.encode("\n")]
    assert tokens.shape == (1, 48)


def test_model_reads_prompts_through_the_sentencepiece_file(sentencepiece_file):
    from tau.backbone import Pi05Config, Pi05Model

    cfg = Pi05Config.from_size(
        "tiny", tokenizer="sentencepiece", tokenizer_path=sentencepiece_file, state_encoding="text", max_token_len=200
    )
    model = Pi05Model(cfg)
    r = cfg.image_size
    obs = model.observation([torch.zeros(2, 3, r, r)], [torch.ones(2, dtype=torch.bool)], ["a", "b"], torch.zeros(2, 8))
    assert obs["tokens"].shape == (2, 200) and int(obs["tokens"].max()) < model.tokenizer.vocab_size
    assert model.compute_loss(obs, torch.zeros(2, cfg.action_horizon, 8)).shape == (2, cfg.action_horizon)


def test_missing_tokenizer_file_names_the_paligemma_file(tmp_path):
    from tau.backbone.tokenizer import SentencePieceTokenizer

    with pytest.raises(FileNotFoundError, match="paligemma_tokenizer.model"):
        SentencePieceTokenizer(str(tmp_path / "nope.model"))
