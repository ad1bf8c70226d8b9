"""Augmentation of training samples: random crops of dynamic clips, time warps, geometry (a turn of the
body frame, body proportions, motion amplitude) and hand dropout, all drawn from one seeded generator.

Mirroring and fixed speeds are precomputed variants of each clip (see :mod:`gesture_model.samples`);
what is here is drawn anew for every batch.
"""

from __future__ import annotations

import numpy as np
import torch

from gesture_model.features import FeatureSpec, evenly_spaced, hand_feature_slices, sequence_pose_slices
from gesture_model.presets import TrainConfig


class Augmenter:
    """The random augmentation of one training run: ``config``'s settings for ``spec``'s inputs."""

    def __init__(self, config: TrainConfig, spec: FeatureSpec, rng: np.random.Generator) -> None:
        self.config = config
        self.spec = spec
        self.rng = rng
        self.hand_slices = hand_feature_slices(spec)
        self.pose_slices = sequence_pose_slices(spec) if spec.kind == "normalized" else None

    def drop_hands(self, x: torch.Tensor) -> torch.Tensor:
        """Static frames ``(B, D)``: each hand's features zeroed with probability ``hand_dropout`` (as if
        the hand detector had missed it); ``x`` itself is left alone."""
        if not (self.config.hand_dropout and self.hand_slices):
            return x
        x = x.clone()
        for block in self.hand_slices:
            drop = torch.from_numpy(self.rng.random(len(x)) < self.config.hand_dropout)
            x[drop, block] = 0.0
        return x

    def crop(self, sequence: np.ndarray) -> np.ndarray:
        spec = self.spec
        min_steps = int(round(self.config.min_window_s * spec.rate_hz))
        max_steps = int(round(self.config.max_window_s * spec.rate_hz)) or len(sequence)
        if min_steps and len(sequence) > min_steps:
            length = int(self.rng.integers(min_steps, min(max_steps, len(sequence)) + 1))
            start = int(self.rng.integers(0, len(sequence) - length + 1))
            sequence = sequence[start : start + length]
        if spec.sequence_steps:
            return evenly_spaced(sequence, spec.sequence_steps).reshape(-1)
        return sequence

    def time_warp(self, batch: np.ndarray, lengths: np.ndarray) -> np.ndarray:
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

    def geometry(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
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

    def augment(self, batch: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Time warp and geometry augmentation of padded crops ``(B, T, D)``, then hand dropout for whole
        crops (as if the hand detector had failed throughout)."""
        config = self.config
        if config.time_warp and batch.shape[1] > 3:
            batch = self.time_warp(batch, mask.sum(axis=1))
        if self.pose_slices is not None and (config.rotate_deg or config.scale_jitter or config.amplitude_jitter):
            batch = self.geometry(batch, mask)
        if config.hand_dropout and self.hand_slices:
            for block in self.hand_slices:
                batch[self.rng.random(len(batch)) < config.hand_dropout, :, block] = 0.0
        return batch
