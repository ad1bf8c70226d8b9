"""Network shapes, the ensemble, masking in the temporal CNN and config round trips."""

from __future__ import annotations

import pytest
import torch

from gesture_model.models import (
    Ensemble,
    MLPClassifier,
    MLPConfig,
    TemporalCNN,
    TemporalCNNConfig,
    build_ensemble,
    build_model,
    config_from_dict,
    config_to_dict,
)


def test_paper_mlp_has_the_papers_layers() -> None:
    model = MLPClassifier(MLPConfig(input_dim=132, n_classes=8))
    sizes = [(layer.in_features, layer.out_features) for layer in model.linear_layers()]
    assert sizes == [(132, 256), (256, 128), (128, 64), (64, 8)]
    assert sum(isinstance(m, torch.nn.ReLU) for m in model.modules()) == 3
    assert model(torch.zeros(5, 132)).shape == (5, 8)


def test_standardisation_buffers_travel_with_the_weights() -> None:
    model = MLPClassifier(MLPConfig(input_dim=3, n_classes=2, hidden=(4,), standardize=True))
    features = torch.tensor([[1.0, 10.0, 100.0], [3.0, 30.0, 300.0]])
    model.set_input_statistics(features)
    state = model.state_dict()
    assert torch.allclose(state["standardizer.mean"], torch.tensor([2.0, 20.0, 200.0]))
    copy = MLPClassifier(model.config)
    copy.load_state_dict(state)
    assert torch.allclose(copy(features), model(features))


def test_temporal_cnn_ignores_padding() -> None:
    torch.manual_seed(0)
    model = TemporalCNN(TemporalCNNConfig(input_dim=6, n_classes=3, channels=(8, 8), kernel_size=3)).eval()
    sequence = torch.randn(1, 12, 6)
    padded = torch.cat([sequence, torch.randn(1, 5, 6) * 10], dim=1)
    mask = torch.tensor([[True] * 12 + [False] * 5])
    alone = model(sequence)
    with_padding = model(padded, mask)
    # Convolutions see a few padded steps at the edge; pooling must not: results stay close.
    assert torch.allclose(alone, model(sequence, torch.ones(1, 12, dtype=torch.bool)), atol=1e-5)
    assert (alone - with_padding).abs().max() < 2.0
    assert model(torch.randn(4, 20, 6)).shape == (4, 3)


def test_one_step_kernels_compute_what_the_convolution_computes() -> None:
    """A kernel of one step runs as linear layers on (B, T, D) (the dynamic `best` preset); it must be
    the same network: the same weights give the same logits as the convolution body, and dropout in
    training keeps about 1 - p of the units, scaled by 1 / (1 - p)."""
    torch.manual_seed(0)
    model = TemporalCNN(TemporalCNNConfig(input_dim=6, n_classes=3, channels=(16, 8), kernel_size=1, dropout=0.25,
                                          standardize=True)).eval()
    x, mask = torch.randn(4, 10, 6), torch.ones(4, 10, dtype=torch.bool)
    mask[0, 7:] = False
    assert model.standardizer is not None
    steps = model.standardizer(x) * mask.unsqueeze(-1)
    hidden = model.body(steps.transpose(1, 2))  # the convolutions, (B, C, T)
    weights = mask.unsqueeze(1).float()
    pooled = torch.cat([(hidden * weights).sum(2) / weights.sum(2),
                        hidden.masked_fill(weights == 0, float("-inf")).amax(2)], dim=1)
    assert torch.allclose(model(x, mask), model.head(pooled), atol=1e-5)
    assert torch.allclose(model(x), model(x, torch.ones(4, 10, dtype=torch.bool)), atol=1e-6)

    # Dropout alone in the body: over 2000 steps of ones, the mean is about 1 and the max 1 / (1 - p).
    only_dropout = TemporalCNN(TemporalCNNConfig(input_dim=16, n_classes=3, channels=(16,), kernel_size=1))
    only_dropout.body, only_dropout.head = torch.nn.Sequential(torch.nn.Dropout(0.25)), torch.nn.Identity()
    pooled_train = only_dropout.train()(torch.ones(1, 2000, 16))
    assert abs(float(pooled_train[0, :16].mean()) - 1.0) < 0.05
    assert torch.allclose(pooled_train[0, 16:], torch.full((16,), 1 / 0.75))
    assert torch.equal(only_dropout.eval()(torch.ones(1, 5, 16)), torch.ones(1, 32))  # no dropout in eval


def test_ensemble_averages_member_logits() -> None:
    members = [MLPClassifier(MLPConfig(input_dim=4, n_classes=3, hidden=(5,))) for _ in range(3)]
    ensemble = Ensemble(members).eval()
    x = torch.randn(2, 4)
    expected = torch.stack([m(x) for m in members]).mean(0)
    assert torch.allclose(ensemble(x), expected)
    with pytest.raises(ValueError):
        Ensemble([])
    assert len(build_ensemble("mlp", MLPConfig(input_dim=4, n_classes=3), 2).members) == 2


def test_configs_round_trip_through_plain_dicts() -> None:
    config = TemporalCNNConfig(input_dim=10, n_classes=7, channels=(16, 32))
    data = config_to_dict(config)
    assert data["channels"] == [16, 32]
    assert config_from_dict("temporal_cnn", data) == config
    assert isinstance(build_model("temporal_cnn", data), TemporalCNN)
    with pytest.raises(ValueError, match="unknown architecture"):
        build_model("transformer", data)
    with pytest.raises(ValueError, match="unknown mlp config fields"):
        config_from_dict("mlp", {"input_dim": 3, "n_classes": 2, "depth": 4})
    with pytest.raises(ValueError, match="odd"):
        TemporalCNNConfig(input_dim=3, n_classes=2, kernel_size=4)


def test_gru_alternative_pools_over_valid_steps() -> None:
    from gesture_model.models import TemporalGRU, TemporalGRUConfig

    torch.manual_seed(0)
    model = TemporalGRU(TemporalGRUConfig(input_dim=5, n_classes=4, hidden=8)).eval()
    sequence = torch.randn(2, 10, 5)
    mask = torch.ones(2, 10, dtype=torch.bool)
    assert model(sequence, mask).shape == (2, 4)
    assert torch.allclose(model(sequence), model(sequence, mask), atol=1e-6)
