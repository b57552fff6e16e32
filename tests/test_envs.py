"""formationkit.envs: the PettingZoo environment and its Gymnasium wrapper pass their libraries' API checks; the
protocol policy reproduces the scenario's run bit for bit; an agent observes only what it holds; reset is
reproducible."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

from conftest import builtin_dict
from formationkit import load_scenario, simulate
from formationkit.envs import CentralizedEnv, FormationEnv, formation_error, protocol_policy
from formationkit.errors import SimulationError
from formationkit.scenarios.load import builtin_names, parse_scenario
from test_protocols import _full_access, _undirected_followers

SRC = Path(__file__).resolve().parents[1] / "src" / "formationkit"


def _env(name: str, t_end: float, *more: str, **options) -> FormationEnv:
    return FormationEnv(name, overrides=[f"simulation.t_end={t_end}", *more], **options)


def _same_dataset(a, b) -> None:
    assert list(a.data_vars) == list(b.data_vars)
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    assert a.attrs == b.attrs


def _node_state(env: FormationEnv, j: int) -> list[np.ndarray]:
    """Writable views of every state entry of node ``j``: its plant's, its law fields', its in-edges'."""
    sim = env.simulator
    X = sim._stepper.X
    layout = sim.runtime.layout
    views = []
    for b in layout.blocks:
        (cols,) = np.nonzero(b.nodes == j)
        views += [b.view(X)[:, c] for c in cols]
    if layout.width_z:
        views.append(layout.law_states(X)[:, j])
    if layout.width_e:
        views += [layout.edge_states(X)[:, e] for e in np.flatnonzero(env.plan.topology.targets == j)]
    return views


def _perturb(env: FormationEnv, j: int, by: float) -> None:
    """Add ``by`` times standard normal draws to every state entry of node ``j``."""
    rng = np.random.default_rng(5)
    for v in _node_state(env, j):
        v += by * rng.normal(size=v.shape)


def _messages(env: FormationEnv, agent: str, obs: np.ndarray) -> np.ndarray:
    layout = env.layout(agent)
    parts = [obs[s] for name, s in layout.items() if name.split(".")[0] in ("relative", "heard", "linked", "delivered")]
    return np.concatenate(parts)


# ---------------------------------------------------------------------------------------------------- the API checks
@pytest.mark.parametrize(("name", "t_end"), [("ch4-ex1", 0.1), ("ch3-ex1", 0.1), ("ch3-lossy-neighbours", 0.1)])
def test_pettingzoo_parallel_api(name, t_end):
    parallel_api_test(_env(name, t_end), num_cycles=1000)


def test_pettingzoo_seed_test():
    parallel_seed_test(lambda: _env("ch3-lossy-neighbours", 0.05), num_cycles=20)


@pytest.mark.parametrize(
    ("name", "t_end", "bound"), [("ch4-ex1", 0.1, None), ("ch4-ex1", 0.1, 1.0), ("ch3-ex1", 0.1, None)]
)
def test_gymnasium_check_env(name, t_end, bound):
    env = CentralizedEnv(name, overrides=[f"simulation.t_end={t_end}"], action_bound=bound)
    check_env(env, skip_render_check=True)
    if bound is not None:
        assert np.all(env.action_space.high == bound) and np.all(env.action_space.low == -bound)


# ---------------------------------------------------------------------------------------------------- protocol policy
@pytest.mark.parametrize(
    ("name", "t_end", "action_steps"),
    [("ch4-ex1", 1.0, 1), ("ch4-ex1", 1.0, 7), ("ch3-ex1", 1.0, 1), ("ch3-lossy-neighbours", 0.5, 3)],
)
def test_the_protocol_policy_is_the_scenarios_run_bit_for_bit(name, t_end, action_steps):
    env = _env(name, t_end, action_steps=action_steps)
    policy = protocol_policy(env)
    obs, _ = env.reset()
    steps = 0
    while env.agents:
        obs, rewards, terminations, truncations, _ = env.step(policy(obs))
        steps += 1
    assert all(truncations.values()) and not any(terminations.values())
    assert steps == -(-env.plan.settings.n_steps // action_steps)
    reference = simulate(env.plan)  # engine numpy, the scenario's seed: `formationkit run` on that engine
    _same_dataset(env.trajectory().dataset, reference.dataset)
    for n, agent in enumerate(env.possible_agents, start=1):  # the default reward: minus the formation error
        assert rewards[agent] == -formation_error(env.simulator, n) <= 0.0
    if name == "ch4-ex1":
        error = reference.dataset.state_error.values[-1, 1:]
        np.testing.assert_allclose([-rewards[a] for a in env.possible_agents], np.linalg.norm(error, axis=1))


@pytest.mark.parametrize("name", ["ch4-ex1", "ch3-ex1"])
def test_the_protocol_policy_is_formationkit_run_bit_for_bit(name, tmp_path):
    """``formationkit run`` on the NumPy engine writes, in trajectory.nc, the environment's episode."""
    import xarray as xr
    from typer.testing import CliRunner

    from formationkit.cli import app

    sets = ["simulation.t_end=0.5", "simulation.engine='numpy'"]
    args = ["run", name, "-o", str(tmp_path / "run"), "--figures", "none"]
    result = CliRunner().invoke(app, args + [a for s in sets for a in ("--set", s)])
    assert result.exit_code == 0, result.output
    env = FormationEnv(name, overrides=sets)
    policy = protocol_policy(env)
    obs, _ = env.reset()
    while env.agents:
        obs, *_ = env.step(policy(obs))
    ours = env.trajectory().dataset
    with xr.open_dataset(tmp_path / "run" / "trajectory.nc") as written:
        for var in ours.data_vars:
            x, y = ours[var].values, written[var].values
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), var


STEPPABLE = [n for n in builtin_names() if load_scenario(n).mission_kind.value != "uav-ugv"]


@pytest.mark.parametrize("name", STEPPABLE)
def test_every_chapter_3_and_4_builtin_passes_the_api_test_and_runs_bit_for_bit(name):
    """Mixed fleets, delays, schedules, loss, a moving curve: the protocol policy is ``simulate`` there too."""
    env = _env(name, 0.1)
    policy = protocol_policy(env)
    obs, _ = env.reset()
    while env.agents:
        obs, *_ = env.step(policy(obs))
    _same_dataset(env.trajectory().dataset, simulate(env.plan).dataset)
    parallel_api_test(env, num_cycles=30)


@pytest.mark.parametrize("variant", [_undirected_followers, _full_access], ids=["edge-adaptive", "full-access"])
def test_the_other_protocols_from_a_parsed_scenario(variant):
    """(4.25)'s per-edge couplings c_ij of agent i's in-edges are in its observation, as recorded."""
    d = builtin_dict("ch4-ex1")
    d["simulation"]["t_end"] = 0.3
    env = FormationEnv(parse_scenario(variant(d), source="ch4-ex1 variant (test)"), action_steps=4)
    policy = protocol_policy(env)
    obs, _ = env.reset()
    while env.agents:
        obs, *_ = env.step(policy(obs))
    ds = env.trajectory().dataset
    _same_dataset(ds, simulate(env.plan).dataset)
    topo = env.plan.topology
    for n, agent in enumerate(env.possible_agents, start=1):  # at t_end, the recorded protocol states
        layout = env.layout(agent)
        into = np.flatnonzero(topo.targets == n)
        assert sum(k.startswith("edge.") for k in layout) == (into.size if "c_edge" in ds else 0)
        for e in into if "c_edge" in ds else ():
            assert obs[agent][layout[f"edge.c_edge.{int(topo.sources[e])}"]] == ds.c_edge.values[-1, e]
        for f in env.plan.protocol.fields:
            assert np.array_equal(obs[agent][layout[f"field.{f.name}"]], np.ravel(ds[f.name].values[-1, n]))


def test_the_centralized_protocol_policy_is_the_scenarios_run_bit_for_bit():
    env = CentralizedEnv("ch4-ex1", overrides=["simulation.t_end=0.5"])
    policy = protocol_policy(env)
    obs, _ = env.reset()
    done = False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        done = terminated or truncated
    assert truncated and not terminated
    _same_dataset(env.parallel.trajectory().dataset, simulate(env.parallel.plan).dataset)


# ---------------------------------------------------------------------------------------------------- actions
def test_an_action_is_the_agents_command():
    """The recorded input of follower 2 is the command it was given, the others' the law's."""
    env = _env("ch4-ex1", 0.3, action_steps=2)
    env.reset()
    u = np.array([0.25, -0.5])
    while env.agents:
        env.step({"agent_2": u})
    ds = env.trajectory().dataset
    recorded = ds.u.values[:-1]  # every saved time but t_end (a step's start: the command then in force)
    assert np.array_equal(recorded[:, 2], np.broadcast_to(u, recorded[:, 2].shape))
    topo = env.plan.topology
    k = int(topo.targets[np.flatnonzero(topo.sources == 2)[0]])  # 2 -> k: k's protocol reacts
    assert not np.array_equal(ds.u.values[:, k], simulate(env.plan).dataset.u.values[:, k])


def test_a_diverging_command_terminates_every_agent():
    env = _env("ch4-ex1", 5.0, "simulation.divergence_limit=50")
    env.reset()
    steps = 0
    while env.agents:
        _, _, terminations, truncations, infos = env.step({"agent_1": [1e4, 1e4]})
        steps += 1
    assert all(terminations.values()) and not any(truncations.values())
    assert infos["agent_1"]["status"] == "diverged" and steps < env.plan.settings.n_steps
    with pytest.raises(SimulationError, match="episode is over"):
        env.step({})


def test_a_custom_terminate_and_reward():
    env = _env("ch4-ex1", 1.0, terminate=lambda sim: sim.t >= 0.1, reward=lambda sim, i: float(i))
    env.reset()
    while env.agents:
        _, rewards, terminations, _, _ = env.step({})
    assert env.simulator.t == pytest.approx(0.1) and all(terminations.values())
    assert rewards == {f"agent_{i}": float(i) for i in range(1, 9)}


def test_bad_actions_and_scenarios_are_refused_clearly():
    env = _env("ch4-ex1", 0.1)
    env.reset()
    with pytest.raises(ValueError, match=r"actions for \['agent_9'\]"):
        env.step({"agent_9": [0.0, 0.0]})
    with pytest.raises(ValueError, match="expected 2 finite numbers"):
        env.step({"agent_1": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="expected finite numbers, or all NaN"):
        env.step({"agent_1": [np.nan, 0.0]})
    with pytest.raises(ValueError, match="action_steps = 0"):
        _env("ch4-ex1", 0.1, action_steps=0)
    with pytest.raises(SimulationError, match="uav-ugv mission's commands cannot be set"):
        _env("ch2-uav-ugv", 0.1)
    with pytest.raises(ValueError, match="expected 16 numbers"):
        CentralizedEnv("ch4-ex1", overrides=["simulation.t_end=0.1"]).step(np.zeros(3))


# ---------------------------------------------------------------------------------------------------- locality
def _non_neighbour(env: FormationEnv, i: int) -> int:
    """A follower that is not an in-neighbour of ``i`` in the scenario's graph, and has an out-neighbour."""
    topo = env.plan.topology
    into = set(topo.sources[topo.targets == i].tolist())
    return next(j for j in range(1, topo.n_nodes) if j != i and j not in into and np.any(topo.sources == j))


def test_an_agent_observes_nothing_of_a_non_neighbour_chapter_4():
    env = _env("ch4-ex1", 1.0)
    env.reset()
    for _ in range(20):
        env.step({})
    i = 1
    j = _non_neighbour(env, i)
    before = {a: env.observe(a) for a in env.possible_agents}
    _perturb(env, j, 0.5)
    after = {a: env.observe(a) for a in env.possible_agents}
    assert np.array_equal(after["agent_1"], before["agent_1"])  # nothing of j's state is read for agent i
    assert not np.array_equal(after[f"agent_{j}"], before[f"agent_{j}"])  # (j's own observation does move)
    # the messages i receives at the next step's start come from its in-neighbours only
    twin = _env("ch4-ex1", 1.0)
    twin.reset()
    for _ in range(20):
        twin.step({})
    obs, _, _, _, _ = env.step({})
    twin_obs, _, _, _, _ = twin.step({})
    assert np.array_equal(_messages(env, "agent_1", obs["agent_1"]), _messages(twin, "agent_1", twin_obs["agent_1"]))
    topo = env.plan.topology
    k = int(topo.targets[np.flatnonzero(topo.sources == j)[0]])  # j -> k: k does hear the perturbation
    assert not np.array_equal(
        _messages(env, f"agent_{k}", obs[f"agent_{k}"]), _messages(twin, f"agent_{k}", twin_obs[f"agent_{k}"])
    )


def test_an_agent_observes_nothing_of_a_non_neighbour_chapter_3():
    """ch3-ex2 (5 robots, 2 neighbours each): robot 1 hears the centre and its 2 nearest; moving the robot
    farthest from it changes nothing it observes, now or at the next step."""

    def run():
        env = _env("ch3-ex2", 1.0)
        env.reset()
        for _ in range(10):
            env.step({})
        return env

    env, twin = run(), run()
    N = env.plan.topology.n_followers
    P = env.simulator.runtime.mission.views(env.simulator.state)[1]
    far = int(np.argmax(np.linalg.norm(P - P[:, :1], axis=0))) + 1
    before = env.observe("agent_1")
    layout = env.layout("agent_1")
    heard = [j for j in range(N + 1) if j != 1 and before[layout[f"linked.{j}"]][0] == 1.0]
    assert far not in heard and len(heard) == env.plan.law.neighbours + 1  # the centre and k robots
    _perturb(env, far, 1e-3)
    assert np.array_equal(env.observe("agent_1"), before)
    assert not np.array_equal(env.observe(f"agent_{far}"), twin.observe(f"agent_{far}"))
    obs, *_ = env.step({})
    twin_obs, *_ = twin.step({})
    assert np.array_equal(_messages(env, "agent_1", obs["agent_1"]), _messages(twin, "agent_1", twin_obs["agent_1"]))
    hears_far = [
        a for a in env.possible_agents if a != f"agent_{far}" and obs[a][env.layout(a)[f"linked.{far}"]][0] == 1.0
    ]
    assert hears_far and all(
        not np.array_equal(_messages(env, a, obs[a]), _messages(twin, a, twin_obs[a])) for a in hears_far
    )


# ---------------------------------------------------------------------------------------------------- reset
def _episode(env: FormationEnv, seed, n: int = 15) -> list[dict]:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(3)
    out = [obs]
    for _ in range(n):
        actions = {a: rng.normal(size=env.command_size) for a in env.agents}
        obs, *_ = env.step(actions)
        out.append(obs)
    return out


def _same_episodes(a: list[dict], b: list[dict]) -> bool:
    return all(x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x) for x, y in zip(a, b))


def test_reset_is_reproducible():
    """ch3-lossy-neighbours draws its losses from the episode's seed: one seed, one episode; None is the
    scenario's seed; another seed, another episode."""
    env = _env("ch3-lossy-neighbours", 0.2)
    first = _episode(env, 11)
    assert _same_episodes(_episode(env, 11), first)
    assert _same_episodes(_episode(_env("ch3-lossy-neighbours", 0.2), 11), first)
    assert not _same_episodes(_episode(env, 12), first)
    assert _same_episodes(_episode(env, None), _episode(env, env.plan.scenario.seed))


# ---------------------------------------------------------------------------------------------------- packaging
def test_only_formationkit_envs_imports_pettingzoo_and_gymnasium():
    offenders = []
    for path in SRC.rglob("*.py"):
        if "envs" in path.relative_to(SRC).parts[:1]:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and not node.level
                else []
            )
            offenders += [f"{path}:{node.lineno}" for n in names if n.split(".")[0] in ("pettingzoo", "gymnasium")]
    assert offenders == []


def test_without_the_extra_the_import_names_it():
    """With PettingZoo missing, ``import formationkit.envs`` says which extra to install."""
    import subprocess
    import sys

    code = "import sys; sys.modules['pettingzoo'] = None\ntry:\n    import formationkit.envs\nexcept ImportError as e:\n    print(e)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=SRC.parents[1])
    assert "pip install 'formationkit[envs]'" in out.stdout and "pettingzoo" in out.stdout
