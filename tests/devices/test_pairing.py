"""The reusable pairing service: codes, tokens (hash only), pairing, resolving, expiry, revocation."""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy.orm import Session

from study_app.devices import service as pairing
from study_app.devices.exceptions import DeviceNotPaired, PairingCodeInvalid
from study_app.devices.models import DevicePairing
from study_app.studies import service


def _study_with_two(db: Session):  # type: ignore[no-untyped-def]
    study = service.create_study(db, design=service.load_preset("paper"), actor="t")
    first = service.register_participant(db, study=study, actor="t")
    second = service.register_participant(db, study=study, actor="t")
    return study, first, second


def test_new_pairing_has_six_digits_and_stores_only_the_token_hash(db: Session) -> None:
    new = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    db.commit()
    assert new.pairing.code is not None and len(new.pairing.code) == 6 and new.pairing.code.isdigit()
    assert new.pairing.token_hash == pairing.hash_token(new.token)
    assert new.token not in (new.pairing.token_hash, new.pairing.code)
    stored = db.get(DevicePairing, new.pairing.id)
    assert stored is not None and stored.paired_at is None
    assert pairing.resolve_token(db, new.token, kind="tablet") == stored
    assert pairing.resolve_token(db, new.token, kind="remote") is None
    assert pairing.resolve_token(db, "not-a-token") is None
    assert pairing.resolve_token(db, None) is None


def test_pairing_uses_up_the_code_and_binds_the_participant(db: Session) -> None:
    study, first, _ = _study_with_two(db)
    new = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    code = new.pairing.code
    assert code is not None
    with pytest.raises(DeviceNotPaired):
        pairing.require_paired(db, new.token, kind="tablet")
    paired = pairing.pair_device(
        db, code=f"{code[:3]} {code[3:]}", kind="tablet", study=study, participant=first
    )
    db.commit()
    assert paired.participant_id == first.id and paired.study_id == study.id and paired.code is None
    assert pairing.require_paired(db, new.token, kind="tablet").id == paired.id
    with pytest.raises(PairingCodeInvalid):
        pairing.pair_device(db, code=code, kind="tablet", study=study, participant=first)


def test_wrong_kind_wrong_code_and_expired_code_do_not_pair(db: Session) -> None:
    study, first, _ = _study_with_two(db)
    new = pairing.create_pairing(db, kind="remote", ttl_s=60)
    code = new.pairing.code
    assert code is not None
    with pytest.raises(PairingCodeInvalid):
        pairing.pair_device(db, code=code, kind="tablet", study=study, participant=first)
    with pytest.raises(PairingCodeInvalid, match="6 digits"):
        pairing.pair_device(db, code="12ab56", kind="remote", study=study)
    new.pairing.code_expires_at -= timedelta(seconds=61)
    db.flush()
    with pytest.raises(PairingCodeInvalid, match="expire"):
        pairing.pair_device(db, code=code, kind="remote", study=study)
    renewed = pairing.renew_code(db, new.pairing, ttl_s=60)
    assert renewed.code is not None
    # A study-wide device (the wizard's remote controller) pairs without a participant.
    remote = pairing.pair_device(db, code=renewed.code, kind="remote", study=study)
    assert remote.participant_id is None
    assert pairing.require_paired(db, new.token, kind="remote", need_participant=False) == remote
    with pytest.raises(DeviceNotPaired):
        pairing.require_paired(db, new.token, kind="remote")


def test_a_new_tablet_for_the_participant_revokes_the_old_one(db: Session) -> None:
    study, first, second = _study_with_two(db)
    old = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    other = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    pairing.pair_device(db, code=old.pairing.code or "", kind="tablet", study=study, participant=first)
    pairing.pair_device(db, code=other.pairing.code or "", kind="tablet", study=study, participant=second)
    new = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    pairing.pair_device(db, code=new.pairing.code or "", kind="tablet", study=study, participant=first)
    db.commit()
    assert pairing.resolve_token(db, old.token) is None
    assert pairing.resolve_token(db, other.token) is not None
    assert pairing.require_paired(db, new.token, kind="tablet").participant_id == first.id
    pairing.revoke(db, new.pairing)
    db.commit()
    assert pairing.resolve_token(db, new.token) is None


def test_unknown_kind_and_bad_ttl_are_refused(db: Session) -> None:
    with pytest.raises(ValueError, match="kind"):
        pairing.create_pairing(db, kind="phone", ttl_s=60)
    with pytest.raises(ValueError, match="positive"):
        pairing.create_pairing(db, kind="tablet", ttl_s=0)


def test_stale_unpaired_pages_are_purged_and_paired_ones_kept(db: Session) -> None:
    study, first, _ = _study_with_two(db)
    stale = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    fresh = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    paired = pairing.create_pairing(db, kind="tablet", ttl_s=60)
    pairing.pair_device(db, code=paired.pairing.code or "", kind="tablet", study=study, participant=first)
    stale.pairing.code_expires_at -= timedelta(days=2)
    paired.pairing.code_expires_at -= timedelta(days=2)
    db.commit()
    assert pairing.purge_stale(db) == 1
    db.commit()
    assert pairing.resolve_token(db, stale.token) is None
    assert pairing.resolve_token(db, fresh.token) is not None
    assert pairing.resolve_token(db, paired.token) is not None
