"""The vicsek/<name>-v<version> registry: ids, overrides, PettingZoo's make, the `vicsek envs` command."""

from __future__ import annotations

import math
import re

import pettingzoo
import pytest

import vicsek_env
import vicsek_env.registry as registry
from vicsek_env.cli import main
from vicsek_env.core.noise import GaussianNoise, UniformNoise
from vicsek_env.core.params import DefaultWeights, LeaderFollowerWeights, UniformRadius
from vicsek_env.envs.parallel_env import VicsekParallelEnv
from vicsek_env.tasks import TASKS


def test_every_id_is_constructible_three_ways():
    ids = registry.list_envs()
    assert len(ids) == len(set(ids)) >= 10
    for env_id in ids:
        assert re.fullmatch(r"vicsek/[a-zA-Z0-9-]+-v[0-9]+", env_id), env_id
        for env in (registry.make(env_id), pettingzoo.make("parallel", env_id)):
            assert isinstance(env, VicsekParallelEnv)
            env.reset(seed=0)
        aec = pettingzoo.make("aec", env_id)
        aec.reset(seed=0)
        assert aec.unwrapped.config.task in TASKS
        assert registry.describe(env_id)


def test_metadata_names_the_id_in_pettingzoo_form():
    for env_id in registry.list_envs():
        name = registry.make(env_id).metadata["name"]
        assert re.fullmatch(r"vicsek_[a-zA-Z0-9_]+_v[0-9]+", name), name
        assert name == env_id.replace("/", "_").replace("-", "_")
    assert pettingzoo.make("aec", "vicsek/order-v1").metadata["name"] == "vicsek_order_v1"
    assert VicsekParallelEnv().metadata["name"] == "vicsek_v1"
    assert VicsekParallelEnv.metadata["name"] == "vicsek_v1"  # the class default is untouched


def test_required_variants_are_present():
    envs = {i: registry.make(i) for i in registry.list_envs()}
    assert {e.config.task for e in envs.values()} == set(TASKS)
    assert {e.params.system for e in envs.values()} == {"I", "II"}
    assert {e.params.boundary for e in envs.values()} == {"periodic", "open"}
    assert any(isinstance(e.params.radius, UniformRadius) for e in envs.values())
    assert any(isinstance(e.params.weights, LeaderFollowerWeights) for e in envs.values())
    sim = envs["vicsek/sim-v0"].params
    assert (sim.L, sim.v, sim.radius, sim.noise, sim.periodic) == (5.0, 0.01, 1.0,
                                                                 UniformNoise(0.6), True)
    assert envs["vicsek/sim-hetero-v0"].params.radius == UniformRadius(0.0, 2.0)
    assert envs["vicsek/turn-v0"].config.target_heading == pytest.approx(math.pi / 2)


def test_overrides_reach_params_and_config():
    env = registry.make("vicsek/order-v1", n=7, system="II", K=3, delta=0.1, max_steps=9)
    assert (env.params.n, env.params.system, env.config.K, env.config.delta,
            env.config.max_steps) == (7, "II", 3, 0.1, 9)
    env = pettingzoo.make("parallel", "vicsek/order-leader-v1", n=5, max_cycles=4)
    assert env.params.weights.leader_of == (-1, 0, 0, 0, 0) and env.config.max_steps == 4
    env = registry.make("vicsek/sim-v0", eta=0.3)
    assert env.params.noise == UniformNoise(0.3)
    g = GaussianNoise(std=0.12, eta=0.4)
    env = pettingzoo.make("parallel", "vicsek/sim-v0", noise=g)  # beats the id's eta
    assert env.params.noise == g
    env = registry.make("vicsek/order-leader-v1", weights=DefaultWeights())  # beats leader
    assert env.params.weights == DefaultWeights()
    with pytest.raises(ValueError, match="not an option"):
        registry.make("vicsek/order-v1", colour="red")


def test_unknown_id():
    with pytest.raises(ValueError, match="not registered"):
        registry.make("vicsek/fly-v0")
    with pytest.raises(Exception, match="fly"):
        pettingzoo.make("parallel", "vicsek/fly-v0")


def test_cli_lists_every_id(capsys):
    assert main(["envs"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == len(registry.list_envs())
    for line, env_id in zip(out, registry.list_envs()):
        assert line.split()[0] == env_id and registry.describe(env_id) in line


def test_every_env_form_merges_overrides_like_make():
    """An override of a quantity the id sets under another name (noise vs the id's eta) wins
    in the PettingZoo, Gymnasium and VecEnv forms alike."""
    from vicsek_env import GaussianNoise
    from vicsek_env.envs.gym_env import VicsekCentralEnv
    from vicsek_env.envs.vec_env import VicsekVecEnv
    from vicsek_env.registry import make, resolve

    noise = GaussianNoise(std=0.3)
    params, config = resolve("vicsek/order-v1", n=5, noise=noise, max_cycles=17)
    assert params.noise == noise and params.n == 5 and config.max_steps == 17
    assert make("vicsek/order-v1", n=5, noise=noise).params.noise == noise
    assert VicsekCentralEnv("vicsek/order-v1", n=5, noise=noise).params.noise == noise
    assert VicsekVecEnv("vicsek/order-v1", 2, n=5, noise=noise).params.noise == noise


@pytest.mark.parametrize(("kw", "match"), [
    (dict(leader=0, weights=DefaultWeights()), r"weights and leader / leader_gain"),
    (dict(leader_gain=3.0, weights=DefaultWeights()), r"weights and leader / leader_gain"),
    (dict(leader_gain=3.0), r"leader_gain = 3\.0 does not apply without leader"),
    (dict(leader=0, leader_gain=True), r"leader_gain = True is invalid"),
    (dict(leader=0, leader_gain="10"), r"leader_gain = '10' is invalid"),
    (dict(leader=0, leader_gain=0.0), r"leader_gain = 0\.0 is invalid"),
    (dict(leader=0, leader_gain=float("nan")), r"leader_gain = nan is invalid"),
])
def test_leader_overrides_that_conflict_or_do_nothing_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        vicsek_env.make("vicsek/order-v1", n=4, **kw)


def test_the_leader_ids_gain_and_an_explicit_weights_still_work():
    env = vicsek_env.make("vicsek/order-leader-v1", leader_gain=3.0)
    assert env.params.weights.gain == 3.0
    env = vicsek_env.make("vicsek/order-leader-v1", weights=DefaultWeights())
    assert isinstance(env.params.weights, DefaultWeights)
