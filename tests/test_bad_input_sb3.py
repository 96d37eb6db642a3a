"""``sb3:PATH`` models: the sidecar and the zip are validated before SB3 (pickle) is reached."""

from __future__ import annotations

import json
import zipfile

import pytest

from agents import sb3_policy
from vicsek_env.control.config import ControlConfig
from vicsek_env.core.params import VicsekParams


@pytest.fixture
def model(tmp_path, monkeypatch):
    def never():  # pragma: no cover - must not be reached
        raise AssertionError("SB3 (pickle) was reached")

    monkeypatch.setattr(sb3_policy, "_sb3", never)
    p = tmp_path / "model.zip"
    with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("data", json.dumps({"x": 1}) * 200)
        zf.writestr("policy.pth", b"\0" * 4000)
    sb3_policy.write_sidecar(p, algo="ppo", form="shared", env_id="vicsek/order-v1",
                             overrides={}, params=VicsekParams(n=5), config=ControlConfig())
    return p


def _side(p):
    return sb3_policy.sidecar_path(p)


SIDECARS = {
    "not json": (lambda s: "{not json", "not JSON"),
    "empty": (lambda s: "", "not JSON"),
    "a list": (lambda s: "[1, 2]", "must be a JSON object"),
    "bad algo": (lambda s: s.replace('"ppo"', '"dqn"'), "algo = 'dqn' is invalid"),
    "bad form": (lambda s: s.replace('"shared"', '"both"'), "form = 'both' is invalid"),
    "bad params": (lambda s: s.replace('"n": 5', '"n": -5'), "invalid params or config"),
    "no params": (lambda s: json.dumps({k: v for k, v in json.loads(s).items()
                                        if k != "params"}), "params is missing"),
}


@pytest.mark.parametrize("case", sorted(SIDECARS))
def test_a_bad_sidecar_is_refused_before_the_zip(model, case):
    edit, msg = SIDECARS[case]
    _side(model).write_text(edit(_side(model).read_text()))
    with pytest.raises(ValueError, match=msg):
        sb3_policy.load(f"sb3:{model}")


ZIPS = {
    "truncated": (lambda b: b[: len(b) // 2], "not a readable zip"),
    "empty": (lambda b: b"", "not a readable zip"),
    "not a zip": (lambda b: b"PK garbage" * 10, "not a readable zip"),
    "flipped data byte": (lambda b: b[:60] + bytes([b[60] ^ 0xFF]) + b[61:], "zip|CRC|damaged"),
}


@pytest.mark.parametrize("case", sorted(ZIPS))
def test_a_damaged_zip_is_refused_before_pickle(model, case):
    edit, msg = ZIPS[case]
    model.write_bytes(edit(model.read_bytes()))
    with pytest.raises(ValueError, match=msg):
        sb3_policy.load(f"sb3:{model}")


def test_a_zip_without_data_is_not_a_model(model):
    with zipfile.ZipFile(model, "w") as zf:
        zf.writestr("other", "x")
    with pytest.raises(ValueError, match="no 'data' member"):
        sb3_policy.load(model)


def test_missing_files(tmp_path, model):
    with pytest.raises(ValueError, match="does not exist"):
        sb3_policy.load(tmp_path / "nosuch.zip")
    _side(model).unlink()
    with pytest.raises(ValueError, match="has no sidecar"):
        sb3_policy.load(model)


def test_the_docstring_warns_about_pickle():
    assert "runs pickle" in sb3_policy.__doc__ and "trust" in sb3_policy.__doc__
