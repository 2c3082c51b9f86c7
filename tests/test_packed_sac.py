"""PackedSAC and PackedReplay: K learners in one process, each the learner it would be alone.

Small networks (64 x 64) throughout: the maths does not depend on the widths.
"""

import io

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from muscoord.bench.torchrl_sac import make_sac, sac_update
from muscoord.config import CONF_DIR, ConfigError
from muscoord.packed_sac import PackedSAC
from muscoord.packing import check_seeds
from muscoord.replay import PackedReplay

OBS, ACT = 11, 8
FIELDS = {"observation": (OBS,), "action": (ACT,), "reward": (1,), "next_observation": (OBS,), "terminated": (1,)}


def algo_config(**overrides):
    algo = OmegaConf.load(CONF_DIR / "algo" / "sac.yaml")
    algo.gamma = 0.9
    algo.hidden = [64, 64]
    for key, value in overrides.items():
        algo[key] = value
    return algo


def pack(seeds, **kwargs):
    return PackedSAC(algo_config(), seeds=seeds, obs_dim=OBS, action_dim=ACT, gamma=0.9, **kwargs)


def member_batch(seed: int, step: int, n: int = 32) -> dict:
    """A batch [n, ...] of seed `seed`'s own data stream at update `step` (no pack involved)."""
    g = torch.Generator().manual_seed(1000 * seed + step)
    return {"observation": torch.randn(n, OBS, generator=g), "action": torch.rand(n, ACT, generator=g) * 2 - 1,
            "reward": torch.randn(n, 1, generator=g), "next_observation": torch.randn(n, OBS, generator=g),
            "terminated": (torch.rand(n, 1, generator=g) < 0.2).float()}


def pack_batch(seeds, step, n=32):
    per_member = [member_batch(s, step, n) for s in seeds]
    return {key: torch.stack([b[key] for b in per_member]) for key in per_member[0]}


def run(sac, steps, start=0):
    """Losses of `steps` updates on each member's own stream: {key: [steps, K]}."""
    outs = [sac.update(pack_batch(sac.seeds, start + i)) for i in range(steps)]
    return {key: torch.stack([o[key] for o in outs]) for key in outs[0]}


# ---------------------------------------------------------------------------- the maths
def copy_into_agent(sac: PackedSAC, agent) -> None:
    """Member 0's weights, targets and log α into an `agent.make_sac` learner."""
    loss = agent.loss
    with torch.no_grad():
        mlp = agent.policy.module[0].module[0]
        for lin, (w, b) in zip([mlp[i] for i in (0, 2, 4)], sac.actor):
            lin.weight.copy_(w[0].T)
            lin.bias.copy_(b[0])
        for params, layers in ((loss.qvalue_network_params, sac.critic), (loss.target_qvalue_network_params, sac.target)):
            flat = params.flatten_keys()
            for j, (w, b) in enumerate(layers):
                flat[f"module.{2 * j}.weight"].copy_(w[0:2].transpose(1, 2))
                flat[f"module.{2 * j}.bias"].copy_(b[0:2])
        loss.log_alpha.copy_(sac.log_alpha[0])


def test_one_member_equals_fast_sac_loss_update_for_update():
    """K=1: the losses of `_FastSACLoss` (held to TorchRL's SACLoss by test_agent.py) on the
    same parameters and noise, every update of 15, and the same parameters after them."""
    sac = pack([7])
    agent = make_sac(algo_config(fast_loss=True), obs_dim=OBS, action_dim=ACT, gamma=0.9, device="cpu")
    copy_into_agent(sac, agent)
    for i in range(15):
        b = member_batch(7, i, n=64)
        terminated = b["terminated"].bool()
        td = TensorDict({"observation": b["observation"], "action": b["action"],
                         "next": {"observation": b["next_observation"], "reward": b["reward"],
                                  "done": terminated, "terminated": terminated}}, [64])
        torch.manual_seed(100 + i)  # the agent's noise: the global generator
        sac.generators["update"][0].manual_seed(100 + i)  # ours: the same stream
        ref = sac_update(agent, td)
        ours = sac.update({k: v.unsqueeze(0) for k, v in b.items()})
        for key in ref:
            assert torch.allclose(ours[key][0], ref[key], rtol=1e-5, atol=1e-5), (i, key, ours[key], ref[key])
    # the parameters moved, and moved alike
    mlp = agent.policy.module[0].module[0]
    assert float((sac.actor[0][0][0].T - mlp[0].weight).detach().abs().max()) < 1e-5
    q = agent.loss.qvalue_network_params.flatten_keys()["module.2.weight"]
    assert float((sac.critic[1][0][0:2].transpose(1, 2) - q).detach().abs().max()) < 1e-5
    assert float((sac.critic[1][0] - pack([7]).critic[1][0]).detach().abs().max()) > 1e-3
    assert sac.step_count(0) == 15


def test_initial_weights_are_pytorch_linear_defaults_and_targets_copy_critics():
    sac = pack([0, 1])
    w = sac.actor[1][0]  # [K, in 64, out 64]
    assert w.abs().max() <= 1 / 8 and w.std() > 0.9 * (1 / 8) / 3 ** 0.5  # U(±1/sqrt(64)): std 1/(8 sqrt 3)
    assert not torch.equal(w[0], w[1])  # each member its own draw
    assert not torch.equal(sac.critic[0][0][0], sac.critic[0][0][1])  # and each twin
    for (w, b), (tw, tb) in zip(sac.critic, sac.target):
        assert torch.equal(w, tw) and torch.equal(b, tb)
    assert torch.equal(sac.log_alpha, torch.zeros(2))  # alpha_init 1


# ---------------------------------------------------------------------------- independence
@pytest.mark.parametrize("seeds", [[1, 3, 5], [5, 3]])
def test_a_member_does_not_depend_on_its_pack(seeds):
    alone = run(pack([3]), 20)
    packed = run(pack(seeds), 20)
    k = seeds.index(3)
    for key in alone:
        torch.testing.assert_close(packed[key][:, k], alone[key][:, 0], rtol=1e-5, atol=1e-6)
    # the members differ from each other: the test compares something
    assert not torch.allclose(packed["loss_qvalue"][:, 0], packed["loss_qvalue"][:, 1])


def test_a_nan_member_leaves_the_others_unchanged():
    alone = run(pack([3]), 10)
    sac = pack([1, 3, 5])
    with torch.no_grad():
        sac.actor[0][0][0, 0, 0] = float("nan")  # member 0 (seed 1) actor
        sac.critic[1][0][1, 0, 0] = float("nan")  # member 0's Q_2
    packed = run(sac, 10)
    assert torch.isnan(packed["loss_actor"][:, 0]).all() and torch.isnan(packed["loss_qvalue"][:, 0]).all()
    for key in alone:
        torch.testing.assert_close(packed[key][:, 1], alone[key][:, 0], rtol=1e-5, atol=1e-6)
    assert torch.isfinite(packed["loss_qvalue"][:, 2]).all()


def test_inactive_members_are_not_updated_and_do_not_disturb_the_others():
    sac, reference = pack([1, 3, 5]), pack([1, 3, 5])
    run(sac, 3)
    run(reference, 3)
    frozen = sac.member_state(0)
    sac.set_active([False, True, True])
    out = run(sac, 5, start=3)
    expected = run(reference, 5, start=3)
    after = sac.member_state(0)
    for part in ("params", "target", "exp_avg", "exp_avg_sq"):
        for name, t in frozen[part].items():
            assert torch.equal(after[part][name], t), (part, name)
    assert after["step"] == frozen["step"] == 3 and sac.step_count(1) == 8
    for key in out:
        torch.testing.assert_close(out[key][:, 1:], expected[key][:, 1:], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="mask of 2 values for a pack of 3"):
        sac.set_active([True, False])


# ---------------------------------------------------------------------------- one member's state
def test_member_state_round_trip_into_another_pack():
    solo = pack([3])
    run(solo, 5)
    buffer = io.BytesIO()
    torch.save(solo.member_state(0), buffer)  # what a checkpoint file does
    buffer.seek(0)
    state = torch.load(buffer, weights_only=False)
    continued = run(solo, 8, start=5)

    other = pack([1, 3, 5])
    run(other, 2)  # the others are at another step: each member keeps its own bias correction
    other.load_member_state(1, state)
    assert other.step_count(1) == 5 and other.step_count(0) == 2
    resumed = run(other, 8, start=5)
    for key in continued:
        torch.testing.assert_close(resumed[key][:, 1], continued[key][:, 0], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="seed 3 into member 0, which is seed 1"):
        other.load_member_state(0, state)


# ---------------------------------------------------------------------------- acting and policy
def test_act_modes_and_warmup_actions_independent_of_the_pack():
    a, b = pack([3]), pack([5, 3])
    obs = torch.randn(2, 4, OBS)
    random_a, random_b = a.act(obs[1:], "random"), b.act(obs, "random")
    assert random_b.shape == (2, 4, ACT) and random_b.abs().max() <= 1
    assert torch.equal(random_a[0], random_b[1]) and not torch.equal(random_b[0], random_b[1])
    torch.testing.assert_close(a.act(obs[1:], "stochastic")[0], b.act(obs, "stochastic")[1])
    det = b.act(obs, "deterministic")
    assert torch.equal(det, b.act(obs, "deterministic")) and det.abs().max() < 1
    assert not torch.equal(det, b.act(obs, "stochastic"))
    with pytest.raises(ConfigError, match="unknown act mode 'greedy'; allowed: random, stochastic, deterministic"):
        b.act(obs, "greedy")
    with pytest.raises(ValueError, match=r"expected \[K=2, n, 11\]"):
        b.act(obs[:1], "random")


def test_member_policy_is_agents_policy_with_the_members_weights():
    sac = pack([1, 3])
    run(sac, 2)
    policy = sac.member_policy(1)
    agent_policy = make_sac(algo_config(), obs_dim=OBS, action_dim=ACT, gamma=0.9, device="cpu").policy
    assert {k: v.shape for k, v in policy.state_dict().items()} == \
           {k: v.shape for k, v in agent_policy.state_dict().items()}
    obs = torch.randn(6, OBS)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        action = policy(TensorDict({"observation": obs}, [6]))["action"]
    torch.testing.assert_close(action, sac.act(torch.stack([obs, obs]), "deterministic")[1])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        noisy = policy(TensorDict({"observation": obs}, [6]))["action"]
    assert noisy.shape == (6, ACT) and not torch.allclose(noisy, action)


# ---------------------------------------------------------------------------- precision and input
def test_bf16_runs_keeps_fp32_state_and_starts_close_to_fp32():
    fp32, bf16 = pack([0, 1]), pack([0, 1], precision="bf16")
    first32, first16 = run(fp32, 1), run(bf16, 1)
    for key in ("loss_qvalue", "loss_actor", "loss_alpha", "entropy"):
        torch.testing.assert_close(first16[key], first32[key], rtol=0.05, atol=0.05)
    assert not torch.equal(first16["loss_qvalue"], first32["loss_qvalue"])  # bf16 really ran
    later = run(bf16, 20, start=1)
    assert all(torch.isfinite(v).all() for v in later.values())
    assert all(v.dtype == torch.float32 for v in later.values())
    assert all(p.dtype == torch.float32 for p in bf16.params + bf16.exp_avg + bf16.exp_avg_sq)
    assert all(t.dtype == torch.float32 for layer in bf16.target for t in layer)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ConfigError, match="unknown precision 'fp16'; allowed: fp32, bf16"):
        pack([0], precision="fp16")
    with pytest.raises(ConfigError, match="unknown precision 'int8'; allowed: fp32, bf16"):
        PackedSAC(algo_config(precision="int8"), seeds=[0], obs_dim=OBS, action_dim=ACT, gamma=0.9)
    assert pack([0]).precision == "fp32" and OmegaConf.load(CONF_DIR / "algo" / "sac.yaml").precision == "fp32"
    for bad, words in (([], "seeds is empty"), ([1, 1], "repeats a seed"), ([1, 2.5], "seed 2.5"),
                       ([True], "seed True"), ([-1], "seed -1"), (3, "must be a list")):
        with pytest.raises(ConfigError, match=words):
            check_seeds(bad)
    with pytest.raises(KeyError, match="no 'terminated'"):
        pack([0]).update({k: v for k, v in pack_batch([0], 0).items() if k != "terminated"})


# ---------------------------------------------------------------------------- replay
def member_rows(seed, start, n):
    g = torch.Generator().manual_seed(seed * 7919 + start)
    return {name: torch.randn(n, *shape, generator=g) for name, shape in FIELDS.items()}


def extend(replay, start, n):
    rows = [member_rows(s, start, n) for s in replay.seeds]
    replay.extend({name: torch.stack([r[name] for r in rows]) for name in FIELDS})


def test_replay_samples_each_member_from_its_own_rows_independent_of_the_pack():
    alone, packed = PackedReplay(50, seeds=[3], fields=FIELDS), PackedReplay(50, seeds=[5, 3], fields=FIELDS)
    for start in (0, 30):  # 60 rows into 50: the ring wraps
        extend(alone, start, 30)
        extend(packed, start, 30)
    assert alone.size == [50] and alone.cursor == [10] and len(packed) == 50
    for _ in range(3):
        a, p = alone.sample(16), packed.sample(16)
        for name in FIELDS:
            assert p[name].shape == (2, 16, *FIELDS[name])
            assert torch.equal(a[name][0], p[name][1])
    # rows are whole transitions of that member, and uniform over its filled rows
    stored = alone.storage["observation"][0]
    rows = torch.cat([member_rows(3, 0, 30)["observation"], member_rows(3, 30, 30)["observation"]])  # 60
    assert torch.equal(stored[:10], rows[50:]) and torch.equal(stored[10:], rows[10:50])
    big = alone.sample(20000)
    hits = (big["observation"][0][:, None, :] == stored[None]).all(-1)  # [B, 50]
    assert (hits.sum(1) == 1).all()  # each sample is one stored row
    counts = hits.sum(0).float()
    assert counts.min() > 300 and counts.max() < 500  # 400 expected per row
    assert torch.equal(hits.float().argmax(1), ((big["reward"][0][:, None] == alone.storage["reward"][0][None]).all(-1)).float().argmax(1))


def test_replay_member_state_round_trip_is_exact():
    solo = PackedReplay(40, seeds=[3], fields=FIELDS)
    extend(solo, 0, 25)
    solo.sample(8)
    state = solo.member_state(0)
    assert state["fields"]["observation"].shape == (25, OBS)  # the filled rows only
    other = PackedReplay(40, seeds=[1, 3], fields=FIELDS)
    extend(other, 0, 10)
    other.load_member_state(1, state)
    assert other.size == [10, 25] and other.cursor == [10, 25]
    for start in (100, 200):
        a, b = solo.sample(8), other.sample(8)
        for name in FIELDS:
            assert torch.equal(a[name][0], b[name][1])
        extend(solo, start, 20)  # member cursors differ in `other`: the general write path
        rows = member_rows(3, start, 20)
        other.extend({name: torch.stack([member_rows(1, start, 20)[name], rows[name]]) for name in FIELDS})
    assert solo.cursor == [25] and other.cursor[1] == 25 and torch.equal(solo.storage["action"][0],
                                                                             other.storage["action"][1])
    # another capacity (a run extended to a larger budget): the rows oldest first, the same samples
    solo_state, grown = solo.member_state(0), PackedReplay(60, seeds=[3], fields=FIELDS)  # solo: a full ring
    grown.load_member_state(0, solo_state)
    oldest_first = torch.cat([solo.storage["action"][0, 25:], solo.storage["action"][0, :25]])
    assert grown.size == [40] and grown.cursor == [40] and torch.equal(grown.storage["action"][0, :40], oldest_first)
    small = PackedReplay(25, seeds=[3], fields=FIELDS)
    small.load_member_state(0, solo_state)  # the newest 25 of its 40 rows
    assert small.size == [25] and small.cursor == [0] and torch.equal(small.storage["action"][0], oldest_first[15:])
    part = PackedReplay(40, seeds=[3], fields=FIELDS)
    extend(part, 0, 25)
    bigger = PackedReplay(60, seeds=[3], fields=FIELDS)
    bigger.load_member_state(0, part.member_state(0))  # not full: the same rows where they were, the same samples
    assert torch.equal(bigger.sample(8)["action"], part.sample(8)["action"])
    with pytest.raises(ValueError, match="member 0 .seed 3. has no rows yet"):
        PackedReplay(30, seeds=[3], fields=FIELDS).sample(4)


def test_replay_feeds_update():
    replay = PackedReplay(100, seeds=[1, 3], fields=FIELDS)
    extend(replay, 0, 60)
    out = pack([1, 3]).update(replay.sample(32))
    assert out["loss_qvalue"].shape == (2,) and torch.isfinite(out["loss_qvalue"]).all()


# ---------------------------------------------------------------------------- static buffers, CUDA graphs
def _state(sac):
    return [t.detach().clone() for t in sac.params + [t for layer in sac.target for t in layer]] + [sac.steps.clone()]


def test_static_buffer_update_equals_the_eager_one():
    """The code path a CUDA graph captures (batch and noise copied into static buffers, the
    update on them, outputs cloned out), run on CPU, gives the eager update's numbers bit for
    bit, also across a stretch with a member inactive (that update runs eagerly) and back."""
    seeds = [0, 1]
    eager, static = pack(seeds), pack(seeds)
    assert not eager.static and not static.static  # CPU: off unless set by hand
    static.static = True
    for step in range(6):
        mask = [True, step not in (2, 3)]
        eager.set_active(mask)
        static.set_active(mask)
        a, b = eager.update(pack_batch(seeds, step)), static.update(pack_batch(seeds, step))
        for key in a:
            assert torch.equal(a[key], b[key]), (step, key)
        assert all(torch.equal(x, y) for x, y in zip(_state(eager), _state(static))), step
    assert static._static_calls == 4  # the inactive stretch went the eager way
    out = static.update(pack_batch(seeds, 6))
    out["loss_qvalue"].add_(1.0)  # a caller's copy: the static buffers are not handed out
    assert not torch.equal(out["loss_qvalue"], static._static["out"]["loss_qvalue"])


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_graph_update_equals_the_eager_one_on_cuda():
    seeds = [0, 1, 2]
    eager, graphed = pack(seeds, device="cuda", cuda_graphs=False), pack(seeds, device="cuda")
    assert graphed.static and not eager.static
    for step in range(8):  # 3 warm-up updates, the capture, replays
        batch = {k: v.cuda() for k, v in pack_batch(seeds, step).items()}
        a, b = eager.update(batch), graphed.update(batch)
        for key in a:
            torch.testing.assert_close(a[key], b[key], rtol=1e-6, atol=1e-7)
    assert graphed._graph is not None
    for x, y in zip(_state(eager), _state(graphed)):
        torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-6)
