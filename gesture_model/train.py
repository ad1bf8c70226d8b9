"""Training: presets, sample preparation, nested epoch selection, calibration and rejection threshold.

Every choice that depends on data (the number of epochs, the softmax temperature, the "no gesture"
threshold) is made on *validation subjects drawn from the training subjects only*: the training
subjects are split into ``inner_folds`` groups of whole subjects, a model is trained on all groups but
one and scored on the left-out group at every ``eval_every`` epochs, and the epoch count with the best
mean validation accuracy wins. The out-of-fold validation logits at that epoch fit the temperature and
the threshold. The final model is then trained on all training subjects for that many epochs. A
subject handed to :func:`train_model` as test data therefore never influences it (see
:func:`gesture_model.evaluate.loso`).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from scipy.optimize import minimize_scalar
from torch import nn

from gesture_model.checkpoint import build_checkpoint, save_checkpoint
from gesture_model.datasets import DYNAMIC_GESTURES, STATIC_GESTURES, Clip, GestureDataset
from gesture_model.features import (
    ARMS_AND_TORSO,
    N_POSE,
    UPPER_BODY,
    FeatureSpec,
    evenly_spaced,
    hand_feature_slices,
    mirror_hands,
    mirror_pose,
    sequence_features,
    sequence_pose_slices,
    static_inputs,
    test_views,
)
from gesture_model.models import (
    Ensemble,
    MLPConfig,
    StandardizedModel,
    TemporalCNNConfig,
    TemporalGRUConfig,
    build_model,
    config_to_dict,
)
from gesture_model.predict import NO_GESTURE, motion_energy, softmax

Task = Literal["static", "dynamic"]
TASKS: tuple[str, ...] = ("static", "dynamic")
PRESET_NAMES: tuple[str, ...] = ("paper", "best")
LABELS: dict[str, tuple[str, ...]] = {"static": STATIC_GESTURES, "dynamic": DYNAMIC_GESTURES}
# Mirroring a person swaps which arm is raised: the meaning of these labels swaps with it.
MIRROR_LABELS: dict[str, str] = {"left": "right", "right": "left"}


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and augmentation. Defaults are the paper's: Adam(0.01, (0.9, 0.999), 1e-8)."""

    optimizer: Literal["adam", "adamw"] = "adam"
    lr: float = 0.01
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    weight_decay: float = 0.0
    batch_size: int = 0  # 0: the whole training set in one batch
    max_epochs: int = 400
    eval_every: int = 4
    label_smoothing: float = 0.0
    mirror: bool = False
    hand_dropout: float = 0.0
    noise_std: float = 0.0
    speeds: tuple[float, ...] = (1.0,)  # dynamic: time-warp factors precomputed as training variants
    min_window_s: float = 0.0  # dynamic: random crops at least this long (0: whole clips) ...
    max_window_s: float = 0.0  # ... and at most this long (0: up to the whole clip)
    # dynamic: geometry augmentation of each training crop, modelling how other people perform a gesture:
    rotate_deg: float = 0.0  # a turn of the body frame about the vertical axis (camera angle), +-degrees
    scale_jitter: float = 0.0  # per-axis body proportions, factors 1 +- this
    amplitude_jitter: float = 0.0  # motion scaled about the crop's mean pose, factors 1 +- this
    time_warp: float = 0.0  # non-uniform tempo: the local speed varies by up to this share
    # dynamic: this many static clips of each training subject (people raising an arm into a pose and
    # holding it), one per static gesture in turn, are examples of an extra label `no_gesture`, so that a
    # live window learns to stay silent on them (0: none; the label set then has no `no_gesture`)
    static_as_none: int = 0
    inner_folds: int = 4
    ensemble: int = 1  # final models trained with different seeds, logits averaged
    calibrate: bool = False
    reject_coverage: float | None = None  # threshold keeps this share of correct validation predictions

    def __post_init__(self) -> None:
        if self.optimizer not in ("adam", "adamw"):
            raise ValueError(f"optimizer must be 'adam' or 'adamw', not {self.optimizer!r}")
        if self.lr <= 0 or self.max_epochs < 1 or self.eval_every < 1 or self.batch_size < 0:
            raise ValueError("lr, max_epochs and eval_every must be positive and batch_size >= 0")
        if self.ensemble < 1:
            raise ValueError("ensemble must be at least 1")
        if self.inner_folds < 2:
            raise ValueError("inner_folds must be at least 2 (epochs are chosen on held-out subjects)")
        if not 0 <= self.hand_dropout < 1 or not 0 <= self.label_smoothing < 1:
            raise ValueError("hand_dropout and label_smoothing must be in [0, 1)")
        if self.reject_coverage is not None and not 0 < self.reject_coverage <= 1:
            raise ValueError("reject_coverage must be in (0, 1]")
        if self.static_as_none < 0:
            raise ValueError("static_as_none must be >= 0")
        if not self.speeds or any(s <= 0 for s in self.speeds):
            raise ValueError("speeds must be positive factors")
        if not (0 <= self.scale_jitter < 1 and 0 <= self.amplitude_jitter < 1 and 0 <= self.time_warp < 1
                and 0 <= self.rotate_deg <= 90):
            raise ValueError("scale_jitter, amplitude_jitter and time_warp must be in [0, 1), rotate_deg in [0, 90]")


@dataclass(frozen=True)
class Preset:
    name: str
    task: Task
    features: FeatureSpec
    architecture: str
    model: dict[str, Any]
    train: TrainConfig
    labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.train.static_as_none and self.task != "dynamic":
            raise ValueError("static_as_none is for the dynamic task")
        # no_gesture is a label exactly when static_as_none asks for it (also after dataclasses.replace).
        gestures = tuple(label for label in self.labels or LABELS[self.task] if label != NO_GESTURE)
        object.__setattr__(self, "labels", gestures + ((NO_GESTURE,) if self.train.static_as_none else ()))


def _presets() -> dict[tuple[str, str], Preset]:
    paper_train = TrainConfig(max_epochs=400, eval_every=4, inner_folds=4)
    return {
        # The paper: (x, y, z, visibility) of the 33 landmarks of the last frame; 256-128-64-8 MLP; Adam 0.01.
        # Full batch, as upstream (batch 216 with drop_last over ~216 clips); epochs chosen on held-out
        # training subjects instead of on the test set.
        ("static", "paper"): Preset(
            name="paper",
            task="static",
            features=FeatureSpec(kind="raw", landmarks=tuple(range(N_POSE)), frames=1, predict_frames=1),
            architecture="mlp",
            model={"hidden": (256, 128, 64)},
            train=paper_train,
        ),
        # Body-frame pose + finger shape from re-extracted hand landmarks, mirrored copies (left <-> right),
        # the last 10 frames of each clip, three networks averaged; see docs/gesture_model.md.
        ("static", "best"): Preset(
            name="best",
            task="static",
            features=FeatureSpec(kind="normalized", landmarks=UPPER_BODY, hands=True, frames=10, predict_frames=10),
            architecture="mlp",
            model={"hidden": (128, 64), "dropout": 0.2, "standardize": True},
            train=TrainConfig(
                optimizer="adamw", lr=5e-3, weight_decay=1e-3, batch_size=256, max_epochs=60, eval_every=4,
                label_smoothing=0.1, mirror=True, hand_dropout=0.15, inner_folds=4, ensemble=3, calibrate=True,
                reject_coverage=0.95,
            ),
        ),
        # The paper has no dynamic model: its MLP and optimiser on its raw input, 8 evenly spaced frames.
        ("dynamic", "paper"): Preset(
            name="paper",
            task="dynamic",
            features=FeatureSpec(kind="raw", landmarks=tuple(range(N_POSE)), sequence_steps=8),
            architecture="mlp",
            model={"hidden": (256, 128, 64)},
            train=paper_train,
        ),
        # Body-frame arms and hands with velocities at 10 Hz, the gesturing arm mirrored to one side, hand
        # dropouts bridged, random 2-3 s crops at five speeds. The network is a 1D CNN with a one-step
        # kernel (128 units per step, then mean and max over the window; wider kernels did worse), two of
        # them averaged (three scored about 0.01 macro-F1 more over three seeds and put the 8-fold LOSO
        # over two minutes). Geometry augmentation, hand dropout and test-time crops (TrainConfig and
        # FeatureSpec options) measured no better on all eight folds; see docs/gesture_model.md. Eight
        # static clips per training subject are examples of no_gesture: on unseen people holding a pose
        # the live window then says no_gesture in 87% of its answers instead of 17%.
        ("dynamic", "best"): Preset(
            name="best",
            task="dynamic",
            features=FeatureSpec(kind="normalized", landmarks=ARMS_AND_TORSO, hands=True, velocity=True,
                                 canonical_arm=True, hand_gap_s=0.4, rate_hz=10.0, window_s=3.0),
            architecture="temporal_cnn",
            model={"channels": (128,), "kernel_size": 1, "dropout": 0.2, "standardize": True},
            train=TrainConfig(
                optimizer="adamw", lr=5e-3, weight_decay=1e-2, batch_size=64, max_epochs=200, eval_every=10,
                label_smoothing=0.1, speeds=(0.8, 0.9, 1.0, 1.1, 1.25), min_window_s=2.0, max_window_s=3.0,
                static_as_none=8, inner_folds=3, ensemble=2, calibrate=True, reject_coverage=0.95,
            ),
        ),
    }


PRESETS: dict[tuple[str, str], Preset] = _presets()


def get_preset(task: str, preset: str) -> Preset:
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, not {task!r}")
    if (task, preset) not in PRESETS:
        raise ValueError(f"preset must be one of {PRESET_NAMES}, not {preset!r}")
    return PRESETS[(task, preset)]


# ------------------------------------------------------------------------------------------ sample building


def clip_label(clip: Clip, labels: Sequence[str], *, mirrored: bool = False) -> int:
    gesture = MIRROR_LABELS.get(clip.gesture, clip.gesture) if mirrored else clip.gesture
    if NO_GESTURE in labels and clip.meta["kind"] == "static":
        gesture = NO_GESTURE  # a held pose, to a dynamic model: static_as_none
    if gesture not in labels:
        raise ValueError(f"clip {clip.clip_id}: gesture {gesture!r} is not one of the labels {list(labels)}")
    return labels.index(gesture)


def _clip_arrays(clip: Clip, mirrored: bool) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    pose, hands, detected = clip.pose, clip.hands, clip.hands_detected
    if mirrored:
        pose = mirror_pose(pose)
        if hands is not None and detected is not None:
            hands, detected = mirror_hands(hands, detected)
    return pose, hands, detected


def clip_inputs(clip: Clip, spec: FeatureSpec, task: str, *, mirrored: bool = False, speed: float = 1.0,
                training: bool = False) -> np.ndarray:
    """Model inputs of a clip: static ``(K, D)`` frames, dynamic ``(L, D)`` sequence or ``(steps * D,)``."""
    pose, hands, detected = _clip_arrays(clip, mirrored)
    if task == "static":
        return static_inputs(pose, spec, hands, detected, last=spec.frames if training else spec.predict_frames)
    sequence = sequence_features(pose, clip.timestamps / speed, spec, hands, detected)
    if spec.sequence_steps:
        return evenly_spaced(sequence, spec.sequence_steps).reshape(-1)
    return sequence


@dataclass
class StaticData:
    """Frame samples ``x`` (N, D), labels ``y`` (N,), and each frame's clip index for clip-level scores."""

    x: torch.Tensor
    y: torch.Tensor
    clip_index: torch.Tensor
    clip_labels: torch.Tensor


@dataclass
class SequenceData:
    """Per clip, a list of variants (speed x mirror) of ``(L, D)`` sequences, and clip labels."""

    variants: list[list[np.ndarray]]
    labels: np.ndarray


FeatureCache = dict[tuple[str, bool, float, bool], np.ndarray]


def _cached_inputs(cache: FeatureCache | None, clip: Clip, spec: FeatureSpec, task: str, *, mirrored: bool,
                   speed: float = 1.0, training: bool = False) -> np.ndarray:
    """:func:`clip_inputs`, memoised per training run: inner folds reuse each clip's features."""
    key = (clip.clip_id, mirrored, speed, training)
    if cache is not None and key in cache:
        return cache[key]
    inputs = clip_inputs(clip, spec, task, mirrored=mirrored, speed=speed, training=training)
    if cache is not None:
        cache[key] = inputs
    return inputs


def build_static(clips: Sequence[Clip], preset: Preset, *, training: bool, cache: FeatureCache | None = None) -> StaticData:
    xs, ys, index, clip_labels = [], [], [], []
    mirrors = (False, True) if training and preset.train.mirror else (False,)
    for number, clip in enumerate(clips):
        clip_labels.append(clip_label(clip, preset.labels))
        for mirrored in mirrors:
            frames = _cached_inputs(cache, clip, preset.features, "static", mirrored=mirrored, training=training)
            xs.append(frames)
            ys += [clip_label(clip, preset.labels, mirrored=mirrored)] * len(frames)
            index += [number] * len(frames)
    return StaticData(
        x=torch.from_numpy(np.concatenate(xs)),
        y=torch.tensor(ys),
        clip_index=torch.tensor(index),
        clip_labels=torch.tensor(clip_labels),
    )


def build_sequences(clips: Sequence[Clip], preset: Preset, *, training: bool,
                    cache: FeatureCache | None = None) -> SequenceData:
    # Sequences stay un-flattened here even for fixed-size (sequence_steps) inputs: crops come first.
    spec = replace(preset.features, sequence_steps=0)
    mirrors = (False, True) if training and preset.train.mirror else (False,)
    speeds = preset.train.speeds if training else (1.0,)
    variants = [
        [_cached_inputs(cache, clip, spec, "dynamic", mirrored=m, speed=s) for m in mirrors for s in speeds]
        for clip in clips
    ]
    labels = np.array([clip_label(clip, preset.labels) for clip in clips])  # no dynamic label is lateral
    return SequenceData(variants=variants, labels=labels)


# --------------------------------------------------------------------------------------------- optimisation


def _optimizer(model: nn.Module, config: TrainConfig) -> torch.optim.Optimizer:
    # foreach: one fused update over all parameters; the per-tensor loop dominates for tiny networks.
    if config.optimizer == "adam":
        return torch.optim.Adam(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps,
                                weight_decay=config.weight_decay, foreach=True)
    return torch.optim.AdamW(model.parameters(), lr=config.lr, betas=config.betas, eps=config.eps,
                             weight_decay=config.weight_decay, foreach=True)


def _pad_arrays(sequences: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    length = max(len(s) for s in sequences)
    batch = np.zeros((len(sequences), length, sequences[0].shape[1]), np.float32)
    mask = np.zeros((len(sequences), length), dtype=bool)
    for row, sequence in enumerate(sequences):
        batch[row, : len(sequence)] = sequence
        mask[row, : len(sequence)] = True
    return batch, mask


def _pad(sequences: Sequence[np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
    batch, mask = _pad_arrays(sequences)
    return torch.from_numpy(batch), torch.from_numpy(mask)


def forward(model: nn.Module, architecture: str, x: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    if architecture in ("temporal_cnn", "temporal_gru"):
        return model(x, mask)
    return model(x)


class _Trainer:
    """Runs epochs for one preset on prepared data; scores clip-level logits on validation data."""

    def __init__(self, preset: Preset, input_dim: int, seed: int) -> None:
        self.preset = preset
        self.config = preset.train
        torch.manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        model_config = {**preset.model, "input_dim": input_dim, "n_classes": len(preset.labels)}
        self.model_config = model_config
        self.model = build_model(preset.architecture, _config_object(preset.architecture, model_config))
        self.optimizer = _optimizer(self.model, self.config)
        self.hand_slices = hand_feature_slices(preset.features)
        self.pose_slices = sequence_pose_slices(preset.features) if preset.features.kind == "normalized" else None

    def prepare(self, data: StaticData | SequenceData) -> None:
        """Fit what the model derives from its training inputs (input statistics) before training."""
        if not isinstance(self.model, StandardizedModel):
            return
        if isinstance(data, StaticData):
            self.model.set_input_statistics(data.x)
        elif self.preset.features.sequence_steps == 0:
            steps = np.concatenate([variant for variants in data.variants for variant in variants])
            self.model.set_input_statistics(torch.from_numpy(steps))

    def epoch(self, data: StaticData | SequenceData) -> None:
        self.model.train()
        if isinstance(data, StaticData):
            self._static_epoch(data)
        else:
            self._sequence_epoch(data)

    def _step(self, x: torch.Tensor, y: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        logits = forward(self.model, self.preset.architecture, x, mask)
        loss = nn.functional.cross_entropy(logits, y, label_smoothing=self.config.label_smoothing)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()

    def _static_epoch(self, data: StaticData) -> None:
        count = len(data.y)
        size = self.config.batch_size or count
        order = torch.from_numpy(self.rng.permutation(count))
        for batch in order.split(size):
            x = data.x[batch]
            if self.config.hand_dropout and self.hand_slices:
                x = x.clone()
                for block in self.hand_slices:
                    drop = torch.from_numpy(self.rng.random(len(batch)) < self.config.hand_dropout)
                    x[drop, block] = 0.0
            if self.config.noise_std:
                x = x + self.config.noise_std * torch.randn_like(x)
            self._step(x, data.y[batch])

    def _crop(self, sequence: np.ndarray) -> np.ndarray:
        spec = self.preset.features
        min_steps = int(round(self.config.min_window_s * spec.rate_hz))
        max_steps = int(round(self.config.max_window_s * spec.rate_hz)) or len(sequence)
        if min_steps and len(sequence) > min_steps:
            length = int(self.rng.integers(min_steps, min(max_steps, len(sequence)) + 1))
            start = int(self.rng.integers(0, len(sequence) - length + 1))
            sequence = sequence[start : start + length]
        if spec.sequence_steps:
            return evenly_spaced(sequence, spec.sequence_steps).reshape(-1)
        return sequence

    def _time_warp(self, batch: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Resample each padded crop ``(B, T, D)`` of ``lengths`` steps along a random smooth monotone
        time axis (people speed up and slow down within a gesture); velocities are scaled by the local
        speed so that they stay derivatives. Padding steps come out as copies of valid steps."""
        count, steps = batch.shape[:2]
        last = np.maximum(lengths - 1, 1).astype(np.float64)[:, None]
        knots = 1.0 + self.config.time_warp * self.rng.uniform(-1.0, 1.0, size=(count, 4))
        # The local speed: linear between four knots spread over each crop.
        u = np.minimum(3.0 * np.arange(steps - 1)[None, :] / np.maximum(last - 1, 1), 3.0)
        knot = np.minimum(np.floor(u).astype(np.intp), 2)
        frac = u - knot
        rows = np.arange(count)[:, None]
        rate = knots[rows, knot] * (1 - frac) + knots[rows, knot + 1] * frac
        rate[np.arange(steps - 1)[None, :] >= last] = 0.0
        positions = np.concatenate([np.zeros((count, 1)), np.cumsum(rate, axis=1)], axis=1)
        positions *= last / np.maximum(positions[rows[:, 0], lengths - 1][:, None], 1e-9)
        positions = np.minimum(positions, last)
        low = np.minimum(np.floor(positions).astype(np.intp), np.maximum(lengths - 2, 0)[:, None])
        share = (positions - low)[..., None].astype(np.float32)
        out = (1 - share) * batch[rows, low] + share * batch[rows, np.minimum(low + 1, steps - 1)]
        if self.pose_slices is not None and self.pose_slices[1] is not None:
            # Local speed: central differences, one-sided at each crop's first and last step.
            step = np.diff(positions, axis=1)
            before = np.concatenate([step[:, :1], step], axis=1)
            after = np.concatenate([step, step[:, -1:]], axis=1)
            index = np.arange(steps)[None, :]
            local = np.where(index == 0, after, np.where(index >= lengths[:, None] - 1, before, 0.5 * (before + after)))
            out[..., self.pose_slices[1]] *= local.astype(np.float32)[..., None]
        return out.astype(np.float32)

    def _geometry(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Rotation about the vertical axis, body proportions and motion amplitude of each padded crop
        ``(B, T, D)``, applied to the body-frame landmarks and (being linear) to their velocities alike."""
        config = self.config
        assert self.pose_slices is not None
        position_slice, velocity_slice = self.pose_slices
        count, steps = batch.shape[:2]
        out = batch.copy()
        xyz = out[..., position_slice].reshape(count, steps, -1, 3)
        weights = mask.astype(np.float32)[:, :, None, None]
        mean = (xyz * weights).sum(axis=1, keepdims=True) / np.maximum(weights.sum(axis=1, keepdims=True), 1.0)
        amplitude = np.asarray(1.0 + config.amplitude_jitter * self.rng.uniform(-1.0, 1.0, size=count), np.float32)
        angle = np.deg2rad(config.rotate_deg * self.rng.uniform(-1.0, 1.0, size=count))
        cos, sin = np.cos(angle), np.sin(angle)
        zero, one = np.zeros(count), np.ones(count)
        # x right, y down, z towards the camera: a turn about y mixes x and z.
        transform = np.stack([np.stack([cos, zero, sin], 1), np.stack([zero, one, zero], 1),
                              np.stack([-sin, zero, cos], 1)], 1)
        transform = transform * (1.0 + config.scale_jitter * self.rng.uniform(-1.0, 1.0, size=(count, 1, 3)))
        transform = transform.astype(np.float32)[:, None]  # (B, 1, 3, 3), applied to row vectors
        scaled = mean + amplitude[:, None, None, None] * (xyz - mean)
        out[..., position_slice] = (scaled @ transform).reshape(count, steps, -1)
        if velocity_slice is not None:
            velocity = out[..., velocity_slice].reshape(count, steps, -1, 3)
            out[..., velocity_slice] = (amplitude[:, None, None, None] * velocity @ transform).reshape(count, steps, -1)
        return out

    def _augment(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Time warp and geometry augmentation of padded crops ``(B, T, D)``, then hand dropout for whole
        crops (as if the hand detector had failed throughout)."""
        config = self.config
        if config.time_warp and batch.shape[1] > 3:
            batch = self._time_warp(batch, mask.sum(axis=1))
        if self.pose_slices is not None and (config.rotate_deg or config.scale_jitter or config.amplitude_jitter):
            batch = self._geometry(batch, mask)
        if config.hand_dropout and self.hand_slices:
            for block in self.hand_slices:
                batch[self.rng.random(len(batch)) < config.hand_dropout, :, block] = 0.0
        return batch

    def _sequence_epoch(self, data: SequenceData) -> None:
        count = len(data.labels)
        size = self.config.batch_size or count
        for batch in np.array_split(self.rng.permutation(count), max(1, int(np.ceil(count / size)))):
            chosen = [self._crop(data.variants[i][int(self.rng.integers(len(data.variants[i])))]) for i in batch]
            y = torch.from_numpy(data.labels[batch])
            if self.preset.features.sequence_steps:
                self._step(torch.from_numpy(np.stack(chosen)), y)
            else:
                padded, mask = _pad_arrays(chosen)
                x = torch.from_numpy(self._augment(padded, mask))
                if self.config.noise_std:
                    x = x + self.config.noise_std * torch.randn_like(x)
                self._step(x, y, torch.from_numpy(mask))

    @torch.no_grad()
    def clip_logits(self, data: StaticData | SequenceData) -> torch.Tensor:
        self.model.eval()
        return clip_logits(self.model, self.preset.architecture, data, self.preset.features)


@torch.no_grad()
def clip_logits(model: nn.Module, architecture: str, data: StaticData | SequenceData,
                spec: FeatureSpec) -> torch.Tensor:
    """One row of logits per clip: static frames are averaged in logit space."""
    model.eval()
    if isinstance(data, StaticData):
        frame_logits = forward(model, architecture, data.x)
        sums = torch.zeros(len(data.clip_labels), frame_logits.shape[1]).index_add_(0, data.clip_index, frame_logits)
        counts = torch.bincount(data.clip_index, minlength=len(data.clip_labels)).clamp(min=1)
        return sums / counts[:, None]
    sequences = [variants[0] for variants in data.variants]
    if spec.sequence_steps:
        return forward(model, architecture, torch.from_numpy(np.stack([evenly_spaced(s, spec.sequence_steps).reshape(-1)
                                                                       for s in sequences])))
    views = [test_views(sequence, spec) for sequence in sequences]
    owner = torch.tensor([number for number, clip_views in enumerate(views) for _ in clip_views])
    x, mask = _pad([view for clip_views in views for view in clip_views])
    logits = forward(model, architecture, x, mask)
    sums = torch.zeros(len(sequences), logits.shape[1], dtype=logits.dtype).index_add_(0, owner, logits)
    return sums / torch.bincount(owner, minlength=len(sequences)).clamp(min=1)[:, None].to(logits.dtype)


def _config_object(architecture: str, values: dict[str, Any]) -> Any:
    config_class = {"mlp": MLPConfig, "temporal_cnn": TemporalCNNConfig, "temporal_gru": TemporalGRUConfig}[architecture]
    return config_class(**values)


def _data_labels(data: StaticData | SequenceData) -> np.ndarray:
    return data.clip_labels.numpy() if isinstance(data, StaticData) else data.labels


def _build(clips: Sequence[Clip], preset: Preset, *, training: bool,
           cache: FeatureCache | None = None) -> StaticData | SequenceData:
    if preset.task == "static":
        return build_static(clips, preset, training=training, cache=cache)
    return build_sequences(clips, preset, training=training, cache=cache)


def _input_dim(data: StaticData | SequenceData, spec: FeatureSpec) -> int:
    if isinstance(data, StaticData):
        return int(data.x.shape[1])
    width = int(data.variants[0][0].shape[1])
    return width * spec.sequence_steps if spec.sequence_steps else width


# ------------------------------------------------------------------------------------ calibration, rejection


def fit_temperature(logits: np.ndarray, labels: np.ndarray) -> float:
    """Temperature minimising the negative log-likelihood of ``softmax(logits / T)`` (Guo et al. 2017)."""
    logits_t = torch.as_tensor(logits, dtype=torch.float64)
    labels_t = torch.as_tensor(labels, dtype=torch.long)

    def nll(log_t: float) -> float:
        return float(nn.functional.cross_entropy(logits_t / np.exp(log_t), labels_t))

    result = minimize_scalar(nll, bounds=(np.log(0.05), np.log(20.0)), method="bounded")
    return float(np.exp(result.x))


def rejection_threshold(probabilities: np.ndarray, labels: np.ndarray, coverage: float) -> float:
    """The confidence below which a prediction is reported as "no gesture".

    Chosen so that ``coverage`` of the correct validation predictions are kept: the (1 - coverage)
    quantile of the top probability over correct predictions.
    """
    correct = probabilities.argmax(axis=1) == labels
    if not correct.any():
        return 0.0
    return float(np.quantile(probabilities.max(axis=1)[correct], 1.0 - coverage))


# ----------------------------------------------------------------------------------------- nested selection


@dataclass
class Selection:
    epochs: int
    curve: list[dict[str, float]]
    validation_logits: np.ndarray
    validation_labels: np.ndarray
    folds: list[list[str]]


def subject_folds(subjects: Sequence[str], n_folds: int, seed: int) -> list[list[str]]:
    """Split subjects into ``n_folds`` groups (at most one per subject), shuffled by ``seed``."""
    if len(subjects) < 2:
        raise ValueError(f"epoch selection needs at least 2 training subjects, got {list(subjects)}")
    order = list(np.random.default_rng(seed).permutation(sorted(subjects)))
    n_folds = min(n_folds, len(order))
    return [sorted(str(s) for s in order[i::n_folds]) for i in range(n_folds)]


def select_epochs(clips: Sequence[Clip], preset: Preset, seed: int, cache: FeatureCache | None = None) -> Selection:
    """Pick the epoch count on inner validation subjects; return their out-of-fold logits at that count."""
    subjects = sorted({str(c.meta["subject"]) for c in clips})
    folds = subject_folds(subjects, preset.train.inner_folds, seed)
    checkpoints = list(range(preset.train.eval_every, preset.train.max_epochs + 1, preset.train.eval_every))
    accuracy = np.zeros((len(folds), len(checkpoints)))
    fold_logits: list[list[np.ndarray]] = []
    fold_labels: list[np.ndarray] = []
    for number, held_out in enumerate(folds):
        train_clips = [c for c in clips if str(c.meta["subject"]) not in held_out]
        val_clips = [c for c in clips if str(c.meta["subject"]) in held_out]
        train_data = _build(train_clips, preset, training=True, cache=cache)
        val_data = _build(val_clips, preset, training=False, cache=cache)
        trainer = _Trainer(preset, _input_dim(train_data, preset.features), seed + 1000 * (number + 1))
        trainer.prepare(train_data)
        labels = _data_labels(val_data)
        logits_at: list[np.ndarray] = []
        for epoch in range(1, preset.train.max_epochs + 1):
            trainer.epoch(train_data)
            if epoch in checkpoints:
                logits = trainer.clip_logits(val_data).numpy()
                logits_at.append(logits)
                accuracy[number, checkpoints.index(epoch)] = float((logits.argmax(1) == labels).mean())
        fold_logits.append(logits_at)
        fold_labels.append(labels)
    weights = np.array([len(labels) for labels in fold_labels], dtype=float)
    mean_accuracy = (accuracy * weights[:, None]).sum(0) / weights.sum()
    # Smooth over neighbouring checkpoints: single-checkpoint peaks on ~50 clips are mostly noise.
    smoothed = np.convolve(np.pad(mean_accuracy, 1, mode="edge"), np.ones(3) / 3, mode="valid")
    best = int(np.argmax(smoothed))
    curve = [{"epoch": e, "val_accuracy": float(a), "smoothed": float(s)}
             for e, a, s in zip(checkpoints, mean_accuracy, smoothed, strict=True)]
    return Selection(
        epochs=checkpoints[best],
        curve=curve,
        validation_logits=np.concatenate([logits[best] for logits in fold_logits]),
        validation_labels=np.concatenate(fold_labels),
        folds=folds,
    )


# --------------------------------------------------------------------------------------------- entry point


@dataclass
class TrainedModel:
    """A trained network with everything a checkpoint stores."""

    preset: Preset
    model: Ensemble
    model_config: dict[str, Any]
    temperature: float
    threshold: float
    training_subjects: list[str]
    metrics: dict[str, Any] = field(default_factory=dict)
    seed: int = 0
    default_fps: float = 20.0
    motion_threshold: float = 0.0

    def to_checkpoint(self) -> dict[str, Any]:
        return build_checkpoint(
            task=self.preset.task,
            preset=self.preset.name,
            labels=list(self.preset.labels),
            feature_spec=self.preset.features,
            architecture=self.preset.architecture,
            model_config=self.model_config,
            model=self.model,
            temperature=self.temperature,
            threshold=self.threshold,
            training_subjects=self.training_subjects,
            metrics=self.metrics,
            extra={
                "train_config": preset_summary(self.preset),
                "seed": self.seed,
                "default_fps": self.default_fps,
                "motion_threshold": self.motion_threshold,
            },
        )

    def save(self, path: str | Path) -> Path:
        return save_checkpoint(self.to_checkpoint(), path)


# Dynamic gestures are movements: a live window whose wrists move less than this share of the slowest
# training clips' motion is reported as "no gesture" before the model is asked.
MOTION_SHARE = 0.25


def motion_threshold_of(clips: Sequence[Clip], spec: FeatureSpec) -> float:
    """Motion gate for live dynamic prediction, from the training clips only."""
    energies = [motion_energy(c.pose, c.timestamps, spec) for c in clips]
    return float(MOTION_SHARE * np.quantile(energies, 0.05)) if energies else 0.0


def none_clips(dataset: GestureDataset, subjects: Sequence[str], per_subject: int) -> list[Clip]:
    """``per_subject`` static clips of each subject, one per static gesture in turn (first repetitions
    first): the `no_gesture` examples of a dynamic model trained with ``static_as_none``."""
    order = {gesture: rank for rank, gesture in enumerate(STATIC_GESTURES)}
    chosen = []
    for subject in subjects:
        clips = dataset.select(kind="static", subjects=[subject]).clips()
        clips.sort(key=lambda c: (int(c.meta["repetition"]), order.get(c.gesture, len(order)), c.clip_id))
        chosen += clips[:per_subject]
    return chosen


def train_model(
    dataset: GestureDataset,
    task: str,
    preset: str | Preset,
    *,
    subjects: Sequence[str] | None = None,
    seed: int = 0,
) -> TrainedModel:
    """Train ``preset`` for ``task`` on ``subjects`` (default: all) with nested epoch selection."""
    chosen = preset if isinstance(preset, Preset) else get_preset(task, preset)
    if chosen.task != task:
        raise ValueError(f"preset {chosen.name!r} is for task {chosen.task!r}, not {task!r}")
    started = time.perf_counter()
    torch.set_num_threads(1)  # tiny networks: threads cost more than they give; folds run in processes
    data = dataset.select(kind=task, subjects=subjects)
    if len(data) == 0:
        raise ValueError(f"no {task} clips for subjects {subjects}")
    if chosen.features.hands and not data.has_hands:
        raise ValueError(
            f"preset {chosen.name!r} uses hand landmarks but the dataset has none: re-import it with "
            "MediaPipe installed (`pip install .[pose]`, then `gesture-model import-iri SRC OUT`)"
        )
    clips = data.clips()
    unknown = sorted({c.gesture for c in clips} - set(chosen.labels))
    if unknown:
        raise ValueError(f"gestures {unknown} are not labels of the {task} task {list(chosen.labels)}")
    gesture_clips = clips
    if chosen.train.static_as_none:
        negatives = none_clips(dataset, data.subjects(), chosen.train.static_as_none)
        if not negatives:
            warnings.warn(f"the dataset has no static clips of {data.subjects()}: the {chosen.name!r} dynamic "
                          "model learns no no_gesture examples (live windows of people holding still may get "
                          "gesture answers)", stacklevel=2)
        clips = gesture_clips + negatives
    cache: FeatureCache = {}
    selection = select_epochs(clips, chosen, seed, cache)
    temperature = fit_temperature(selection.validation_logits, selection.validation_labels) if chosen.train.calibrate else 1.0
    val_probabilities = softmax(selection.validation_logits, temperature)
    threshold = (
        rejection_threshold(val_probabilities, selection.validation_labels, chosen.train.reject_coverage)
        if chosen.train.reject_coverage is not None
        else 0.0
    )
    train_data = _build(clips, chosen, training=True, cache=cache)
    members = []
    for member in range(chosen.train.ensemble):
        trainer = _Trainer(chosen, _input_dim(train_data, chosen.features), seed + member)
        trainer.prepare(train_data)
        for _ in range(selection.epochs):
            trainer.epoch(train_data)
        members.append(trainer.model.eval())
    model = Ensemble(members).eval()
    val_predictions = val_probabilities.argmax(1)
    metrics = {
        "epochs": selection.epochs,
        "inner_folds": selection.folds,
        "validation_accuracy": float((val_predictions == selection.validation_labels).mean()),
        "validation_curve": selection.curve,
        "validation_nll": float(-np.log(val_probabilities[np.arange(len(val_predictions)),
                                                         selection.validation_labels] + 1e-12).mean()),
        "train_seconds": time.perf_counter() - started,
        "n_clips": len(clips),
    }
    fps = [float(c.meta["fps"]) for c in clips if float(c.meta["fps"]) > 0]
    return TrainedModel(
        default_fps=float(np.median(fps)) if fps else 20.0,
        motion_threshold=motion_threshold_of(gesture_clips, chosen.features) if task == "dynamic" else 0.0,
        preset=chosen,
        model=model,
        model_config=config_to_dict(_config_object(chosen.architecture, trainer.model_config)),
        temperature=temperature,
        threshold=threshold,
        training_subjects=data.subjects(),
        metrics=metrics,
        seed=seed,
    )


def preset_summary(preset: Preset) -> dict[str, Any]:
    """A JSON-able description of a preset (stored in checkpoints)."""
    train = asdict(preset.train)
    train["betas"] = list(preset.train.betas)
    train["speeds"] = list(preset.train.speeds)
    return {"name": preset.name, "task": preset.task, "architecture": preset.architecture, "train": train}
