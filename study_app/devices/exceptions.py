"""Errors of device pairing; each message says what to do next."""

from __future__ import annotations


class DeviceError(ValueError):
    """A device request that cannot be carried out (answered 400 unless a subclass says otherwise)."""


class PairingError(DeviceError):
    """Base of the pairing errors (devices/service.py)."""


class PairingCodeInvalid(PairingError):
    """No open pairing has this code: it was mistyped, has expired or was used already."""


class DeviceNotPaired(PairingError):
    """The device token is unknown, revoked, or not paired (yet) to a participant."""
