"""Config validation: every field of every config dataclass is checked at construction.

An invalid value raises a typed :class:`~swarm_env.errors.ConfigError` (or
:class:`~swarm_env.errors.UnknownConfigKeyError`) naming ``Class.field``, the value and the valid range,
never a raw builtin ``TypeError``/``ValueError``/``OverflowError``; and every config that is accepted
gives an env whose observations, rewards and numeric infos stay finite.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import swarm_env
from swarm_env import (
    SCENARIOS,
    ConfigError,
    FaultProcess,
    FaultSpec,
    Formation,
    LeaderRoute,
    Limits,
    ParamUncertainty,
    QbotParams,
    QuadParams,
    RewardWeights,
    ScenarioConfig,
    SensorNoise,
    SimConfig,
    SwarmSim,
    Turbulence,
    UnknownConfigKeyError,
)
from swarm_env.battery import Battery

NAN, INF = float("nan"), float("inf")
BASE = SCENARIOS["random_faults"]  # every optional feature on: faults, turbulence, noise, uncertainty, battery
BASE_SPEC = FaultSpec(vehicle=0, motor="rear", kind="loss_of_effectiveness", onset_s=0.1, magnitude=0.7)

# nested config dataclasses: the ScenarioConfig field that holds them and the instance the tests start from
NESTED = {
    QuadParams: ("vehicle", BASE.vehicle),
    LeaderRoute: ("leader", BASE.leader),
    Formation: ("formation", BASE.formation),
    Limits: ("limits", BASE.limits),
    QbotParams: ("qbot", BASE.qbot),
    Turbulence: ("turbulence", BASE.turbulence),
    SensorNoise: ("sensor_noise", BASE.sensor_noise),
    ParamUncertainty: ("param_uncertainty", BASE.param_uncertainty),
    Battery: ("battery", BASE.battery),
    RewardWeights: ("reward_weights", BASE.reward_weights),
    FaultProcess: ("faults", BASE.faults),
    FaultSpec: ("faults", BASE_SPEC),
}

# every field, recursively: (class, field name)
FIELDS = [(ScenarioConfig, f.name) for f in dataclasses.fields(ScenarioConfig)] + [
    (cls, f.name) for cls in NESTED for f in dataclasses.fields(cls)
]

# grouped by kind, one kind per line (kept unformatted for that)
SPECIAL = [
    NAN,
    INF,
    -INF,
    1e40,
    -1e40,
    1e300,
    -1e300,
    0,
    0.0,
    -0.0,
    -1,
    -1.0,
    1,
    2,
    3,
    0.5,
    1e-300,
    True,
    False,
    None,
    "abc",
    "1",
    "",
    1j,
    complex(1.0, 0.0),
    10**400,
    [],
    [1.0],
    [1.0, 2.0],
    [1.0, 2.0, 3.0],
    [1.0] * 4,
    ["a", "b"],
    (NAN, 0.0),
    (0.0, INF),
    (2.0, 1.0),
    (1.0, 2.0),
    ((0.0, 0.0),),
    ((0.0, 0.0), (1.0, 1.0)),
    ((NAN, 0.0), (1.0, 1.0)),
    ((1e40, 0.0), (1.0, 1.0)),
    {},
    {"bogus": 1},
    np.float32(0.5),
    np.float64(NAN),
    np.float64(INF),
    np.int64(3),
    np.int32(-1),
    np.bool_(True),
    np.array([1.0, 2.0]),
    np.array([0.1, 0.1, 0.1]),
    "residual",
    "grid",
    "bias",
    "rear",
    "stuck",
]
"""Adversarial values: non-finite, huge, zero, negative, wrong types, wrong lengths, numpy scalars."""

FACTORS = [0.0, 1e-6, 1e-3, 0.1, 0.5, 0.9, 1.1, 2.0, 10.0, 1e3, 1e6, -1.0, -0.5]


def _default(cls, name):
    if cls is ScenarioConfig:
        return getattr(BASE, name)
    return getattr(NESTED[cls][1], name)


def _scaled(value, factor):
    """``value`` with every number scaled by ``factor`` (None when it has no numbers)."""
    if isinstance(value, (bool, np.bool_)) or value is None or isinstance(value, str):
        return None
    if isinstance(value, (int, float)):
        return type(value)(value * factor) if isinstance(value, float) else int(round(value * factor))
    if isinstance(value, tuple):
        parts = [_scaled(v, factor) for v in value]
        return None if any(p is None for p in parts) else tuple(parts)
    return None


@st.composite
def field_and_value(draw):
    cls, name = draw(st.sampled_from(FIELDS))
    default = _default(cls, name)
    options = [
        st.sampled_from(SPECIAL),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(10**6), 10**6),
        st.lists(st.floats(-1e3, 1e3), max_size=4).map(tuple),
    ]
    scaled = [v for v in (_scaled(default, f) for f in FACTORS) if v is not None]
    if scaled:  # near-valid values: the default scaled, also as numpy scalars
        options.append(st.sampled_from(scaled))
        if isinstance(default, float):
            options.append(st.sampled_from([np.float32(v) for v in scaled]))
    return cls, name, draw(st.one_of(options))


NEAR = [0.5, 0.8, 0.95, 1.05, 1.25, 2.0]
CHOICES = {
    (ScenarioConfig, "action_mode"): ["motors", "residual"],
    (ScenarioConfig, "followers"): [None, ("qball", "qball"), ("qball", "qbot"), ["qball", "qbot"]],
    (Formation, "shape"): ["vee", "line", "column", "grid"],
    (FaultSpec, "kind"): ["loss_of_effectiveness", "stuck", "float", "hard_over"],
    (FaultSpec, "motor"): [0, 3, np.int64(2), "front", "u4"],
    (ScenarioConfig, "max_cycles"): [None, 1, 5, np.int64(15)],
    (LeaderRoute, "initial_heading"): [None, 0.0, -3.0, np.float32(6.0)],
    (FaultProcess, "max_faulty_vehicles"): [None, 0, 1, np.int64(2)],
    (Formation, "offsets"): [None, ((-0.5, -0.6), (-0.5, 0.6))],
    (Formation, "start_positions"): [None, ((-0.5, 0.8), (-0.8, -0.5))],
    (ScenarioConfig, "turbulence"): [None, False, True, 0.3, np.float32(0.1)],
    (ScenarioConfig, "sensor_noise"): [None, True, np.bool_(False)],
    (ScenarioConfig, "param_uncertainty"): [None, True],
    (ScenarioConfig, "faults"): [None, (), BASE_SPEC, [BASE_SPEC], dict(vehicle_fault_prob=1.0, onset_s=(0.0, 0.2))],
}


@st.composite
def near_valid_field(draw):
    """A field and a plausible value for it: the default scaled a little, a valid choice, a numpy type."""
    cls, name = draw(st.sampled_from(FIELDS))
    default = _default(cls, name)
    if (cls, name) in CHOICES:
        return cls, name, draw(st.sampled_from(CHOICES[(cls, name)]))
    if isinstance(default, (bool, np.bool_)):
        return cls, name, draw(st.sampled_from([True, False, np.bool_(True)]))
    scaled = [v for v in (_scaled(default, f) for f in NEAR) if v is not None]
    if isinstance(default, float):
        scaled += [np.float32(v) for v in scaled] + [np.float64(default)]
    return cls, name, draw(st.sampled_from(scaled or [default]))


def _overrides(changes: dict) -> dict:
    """Scenario overrides from ``{(cls, field): value}``; constructing the nested dataclasses happens here."""
    out = {}
    nested: dict = {}
    for (cls, name), value in changes.items():
        if cls is ScenarioConfig:
            out[name] = value
        else:
            nested.setdefault(cls, {})[name] = value
    for cls, fields in nested.items():
        top, base = NESTED[cls]
        obj = dataclasses.replace(base, **fields)
        out[top] = (obj,) if cls is FaultSpec else obj
    return out


def _assert_finite(where, obs, rewards, infos):
    for agent, o in obs.items():
        assert np.isfinite(o).all(), f"{where}: non-finite observation of {agent}: {o}"
    for agent, r in rewards.items():
        assert math.isfinite(r), f"{where}: non-finite reward of {agent}: {r}"

    def walk(path, value):
        if isinstance(value, dict):
            for k, v in value.items():
                if k != "fault_onset_s":  # documented: inf for a healthy motor (it never fails)
                    walk(f"{path}.{k}", v)
        elif isinstance(value, (float, int, np.ndarray, np.number)) and not isinstance(value, bool):
            arr = np.asarray(value)
            if arr.dtype.kind in "fiu":
                assert np.isfinite(arr).all(), f"{where}: non-finite info {path}: {value}"

    walk("infos", infos)


def _construct_or_run(changes: dict, steps: int = 20) -> str:
    """Either the config is rejected with a package error, or the env runs with finite outputs."""
    try:
        # BASE.replace, not make_scenario: make_scenario turns a stray TypeError into a ConfigError
        config = BASE.replace(**_overrides(changes))
    except (ConfigError, UnknownConfigKeyError) as e:
        assert type(e) in (ConfigError, UnknownConfigKeyError)
        return "rejected"
    try:
        env = swarm_env.parallel_env(config)
    except ConfigError as e:  # the one refusal left to the env: residual mode needs a base policy to correct
        assert config.action_mode == "residual" and "base policy" in str(e), e
        return "rejected"
    obs, infos = env.reset(seed=0)
    _assert_finite("reset", obs, {}, infos)
    hover = np.full(4, 2.0 * env.params.hover_thrust / env.params.max_thrust - 1.0, dtype=np.float32)
    for k in range(steps):
        if not env.agents:
            break
        obs, rewards, _, _, infos = env.step({a: hover for a in env.agents})
        _assert_finite(f"step {k}", obs, rewards, infos)
    return "ran"


# derandomize: the same examples on every run (reproducible in CI), and no .hypothesis/ database in the repo
PROPERTY = dict(deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow])


@settings(max_examples=150, **PROPERTY)
@given(field_and_value())
def test_any_single_field_is_rejected_with_a_config_error_or_runs_finite(draw):
    cls, name, value = draw
    event(_construct_or_run({(cls, name): value}))


@settings(max_examples=80, **PROPERTY)
@given(st.lists(near_valid_field(), min_size=2, max_size=5), st.lists(field_and_value(), max_size=1))
def test_several_fields_at_once_are_rejected_or_run_finite(plausible, adversarial):
    event(_construct_or_run({(cls, name): value for cls, name, value in plausible + adversarial}, steps=10))


def test_the_property_tests_cover_every_field():
    # every nested config dataclass of ScenarioConfig (and of its faults) is drawn into, field by field
    for f in dataclasses.fields(ScenarioConfig):
        value = getattr(BASE, f.name)
        if dataclasses.is_dataclass(value):
            assert type(value) in NESTED and NESTED[type(value)][0] == f.name
    assert len(FIELDS) == sum(len(dataclasses.fields(c)) for c in (ScenarioConfig, *NESTED))


# ----------------------------------------------------------------------------- the findings
def test_leader_initial_heading_must_be_finite():
    pattern = r"LeaderRoute.initial_heading must be None or a heading in \[-2 pi, 2 pi\] \[rad\], got {}"
    with pytest.raises(ConfigError, match=pattern.format("nan")):
        swarm_env.parallel_env("random_faults", leader=LeaderRoute(initial_heading=NAN))
    with pytest.raises(ConfigError, match=pattern.format("inf")):
        LeaderRoute(initial_heading=INF)
    with pytest.raises(ConfigError, match=pattern.format(r"'north' \(str\)")):
        LeaderRoute(initial_heading="north")
    assert LeaderRoute(initial_heading=np.float32(1.0)).initial_heading == 1.0


def test_formation_offsets_and_start_positions_must_be_finite():
    with pytest.raises(
        ConfigError,
        match=r"Formation.offsets must be a sequence of at least 1 \(f\*, l\*\) pairs of "
        r"finite numbers .* got \(\(nan, 0.0\),\)",
    ):
        Formation(offsets=((NAN, 0.0),))
    with pytest.raises(ConfigError, match=r"Formation.start_positions must be .*\(x, y\) pairs.* got \(\(0.0, inf\),"):
        Formation(start_positions=((0.0, INF), (1.0, 1.0)))
    with pytest.raises(ConfigError, match=r"Formation.start_positions must be .* got \(\(1, 2, 3\),\)"):
        Formation(start_positions=((1, 2, 3),))


def test_sensor_noise_is_bounded_so_float32_observations_cannot_overflow():
    with pytest.raises(ConfigError, match=r"SensorNoise.position_std must be in \[0, 1\] \[m\], got 1e\+40"):
        swarm_env.parallel_env("random_faults", sensor_noise=SensorNoise(position_std=1e40))
    with pytest.raises(ConfigError, match=r"SensorNoise.rate_std must be in \[0, 1\] \[rad/s\], got -0.1"):
        SensorNoise(rate_std=-0.1)


def test_episode_length_and_flags_are_typed_and_bounded():
    with pytest.raises(
        ConfigError,
        match=r"ScenarioConfig.episode_seconds must be a positive finite number <= 100000 "
        r"\[s\], got inf",
    ):
        swarm_env.parallel_env("random_faults", episode_seconds=INF)
    with pytest.raises(ConfigError, match=r"ScenarioConfig.oracle_observations must be True or False, got 'no'"):
        swarm_env.parallel_env("random_faults", oracle_observations="no")
    with pytest.raises(
        ConfigError,
        match=r"ScenarioConfig.max_cycles must be None or an integer in \[1, 5000000\] "
        r"\[control steps\], got True \(bool\)",
    ):
        swarm_env.parallel_env("random_faults", max_cycles=True)
    with pytest.raises(ConfigError, match=r"ScenarioConfig.max_cycles .* got 2.5 \(float\)"):
        swarm_env.parallel_env("random_faults", max_cycles=2.5)
    with pytest.raises(ConfigError, match=r"LeaderRoute.loop must be True or False, got 'no' \(str\)"):
        swarm_env.parallel_env("random_faults", leader=LeaderRoute(loop="no"))
    # numpy scalars are fine and come back as Python numbers
    cfg = swarm_env.make_scenario(
        "random_faults", max_cycles=np.int64(7), oracle_observations=np.bool_(True), episode_seconds=np.float32(12.0)
    )
    assert (cfg.max_cycles, cfg.oracle_observations, cfg.episode_seconds) == (7, True, 12.0)
    assert type(cfg.max_cycles) is int and type(cfg.oracle_observations) is bool and type(cfg.episode_seconds) is float


def test_fault_process_fields_fail_at_construction_not_at_reset():
    with pytest.raises(
        ConfigError,
        match=r"FaultProcess.max_faulty_vehicles must be None or an integer >= 0, got 1.5 "
        r"\(float\)",
    ):
        FaultProcess(max_faulty_vehicles=1.5)
    with pytest.raises(ConfigError, match=r"FaultProcess.max_faulty_vehicles .* got True \(bool\)"):
        FaultProcess(max_faulty_vehicles=True)
    with pytest.raises(
        ConfigError,
        match=r"FaultProcess.motors_per_vehicle must be a \(low, high\) pair of integers "
        r"with 1 <= low <= high <= 4, got \(1.5, 2\)",
    ):
        FaultProcess(motors_per_vehicle=(1.5, 2))
    with pytest.raises(ConfigError, match=r"FaultProcess.kinds must be a non-empty sequence of \(kind, weight\) pairs"):
        FaultProcess(kinds="abc")
    assert FaultProcess(max_faulty_vehicles=np.int64(1)).max_faulty_vehicles == 1


def test_fault_process_bias_is_bounded_by_the_vehicles_max_thrust():
    with pytest.raises(
        ConfigError,
        match=r"SimConfig.faults: FaultProcess.bias = \(-100.0, 100.0\) N exceeds F_max = "
        r"6.0 N \(vehicle.max_thrust\)",
    ):
        SimConfig(faults=FaultProcess(bias=(-100, 100)))
    with pytest.raises(ConfigError, match=r"bias fault of 7.0 N on vehicle 0 exceeds F_max = 6.0 N"):
        SimConfig(faults=(FaultSpec(0, "rear", "bias", 1.0, 7.0),))
    SimConfig(faults=FaultProcess(bias=(-6.0, 6.0)))  # the bound itself is fine
    # a bigger vehicle (its motors strong enough to hold full speed: k_q F_max = 3.3 N m of drag torque)
    SimConfig(vehicle=QuadParams(max_thrust=200.0, max_motor_torque=5.0), faults=FaultProcess(bias=(-100, 100)))


def test_wrong_types_give_config_errors_not_builtin_errors():
    with pytest.raises(
        ConfigError,
        match=r"ScenarioConfig.wind must be 3 numbers, each in \[-30, 30\] \[m/s\], got "
        r"'abc' \(str\)",
    ):
        swarm_env.parallel_env("random_faults", wind="abc")
    with pytest.raises(ConfigError, match=r"ScenarioConfig.wind speed .* = 35 m/s exceeds 30 m/s"):
        swarm_env.parallel_env("random_faults", wind=(0.0, 21.0, 28.0))
    with pytest.raises(ConfigError, match=r"FaultSpec.onset_s must be in \[0, 100000\] \[s\], got '1' \(str\)"):
        FaultSpec(vehicle=0, motor="rear", kind="float", onset_s="1")
    with pytest.raises(ConfigError, match=r"FaultSpec.vehicle must be an integer >= 0, got True \(bool\)"):
        FaultSpec(vehicle=True, motor="rear", kind="float", onset_s=1.0)
    with pytest.raises(ConfigError, match=r"FaultSpec.magnitude: a 'bias' fault needs a finite magnitude, got 1j"):
        FaultSpec(vehicle=0, motor="rear", kind="bias", onset_s=1.0, magnitude=1j)
    with pytest.raises(ConfigError, match=r"ScenarioConfig.physics_hz must be in \[1, 100000\] \[Hz\], got None"):
        swarm_env.parallel_env("random_faults", physics_hz=None)
    with pytest.raises(ConfigError, match=r"ScenarioConfig.num_followers must be an integer in \[1, 10000\], got 2.0"):
        swarm_env.parallel_env("random_faults", num_followers=2.0)
    with pytest.raises(ConfigError, match=r"QuadParams.inertia must be 3 numbers, .* got \(0.03, 0.03\)"):
        QuadParams(inertia=(0.03, 0.03))
    with pytest.raises(ConfigError, match=r"ScenarioConfig.leader must be a LeaderRoute \(or a dict of its fields\)"):
        swarm_env.parallel_env("random_faults", leader="paper")
    with pytest.raises(
        UnknownConfigKeyError,
        match=r"ScenarioConfig.leader: unexpected keyword argument 'sped': unknown LeaderRoute key",
    ):
        swarm_env.parallel_env("random_faults", leader={"sped": 0.2})
    with pytest.raises(ConfigError, match=r"faults: a FaultSpec needs the field\(s\) \['onset_s'\]"):
        swarm_env.parallel_env("random_faults", faults=[{"vehicle": 0, "motor": "rear", "kind": "float"}])


def test_physical_bounds_with_their_reasons():
    with pytest.raises(
        ConfigError,
        match=r"physics_hz = 20 Hz is too low for the vehicle: its fastest mode is 200 "
        r"rad/s .* physics_hz >= 80 Hz",
    ):
        SimConfig(
            vehicle=QuadParams(spin_up_time_constant=1 / 200, spin_down_time_constant=1 / 200),
            physics_hz=20,
            control_hz=10,
        )
    with pytest.raises(ConfigError, match=r"fastest mode is 2000 rad/s .*1/spin_down_time_constant = 2000"):
        SimConfig(vehicle=QuadParams(spin_down_time_constant=1 / 2000))  # a fast spin-down alone is caught too
    # the Dryden filters are discretised exactly for any step / time-constant ratio (swarm_env.dryden)
    SimConfig(turbulence=Turbulence(length_scale=0.1), wind=(30.0, 0.0, 0.0), control_hz=10)
    with pytest.raises(ConfigError, match=r"param_uncertainty.inertia_rel = 0.4 can make the inertia tensor singular"):
        SimConfig(vehicle=QuadParams(inertia_xz=0.03), param_uncertainty=ParamUncertainty(inertia_rel=0.4))
    # the formation law of the cascade policies needs d != 0 (Eq. 20): the residual env's base policy says so
    import agents
    from agents.errors import DesignError

    with pytest.raises(DesignError, match=r"singular for a control-point offset d = 0"):
        agents.residual_env("nominal", formation=Formation(control_offset=0.0))
    with pytest.raises(
        ConfigError,
        match=r"FaultSpec.magnitude 20.0 is invalid for a 'over_effectiveness' fault; "
        r"need magnitude > 1 .* and <= 10",
    ):
        FaultSpec(0, "rear", "over_effectiveness", 1.0, 20.0)


# ----------------------------------------------------------------------------- start positions
def test_followers_must_start_inside_the_arena():
    with pytest.raises(
        ConfigError,
        match=r"30 of 40 followers start outside the arena \|x\|, \|y\| < 4 m \(starts "
        r"from the formation slots widened by formation.start_jitter = 0.1 m\): "
        r"uav_10 at \(-0.141, 4.38\), .* and 25 more; enlarge limits."
        r"arena_half_size \(> 14.4 m\), reduce formation.spacing",
    ):
        swarm_env.parallel_env("nominal", num_followers=40)
    with pytest.raises(
        ConfigError,
        match=r"1 of 2 followers start outside the arena .* formation.start_positions "
        r"widened by formation.start_jitter = 0.1 m\): uav_1 at \(3.95, 0\); move "
        r"formation.start_positions inside, enlarge limits.arena_half_size "
        r"\(> 4.05 m\)",
    ):
        SimConfig(formation=Formation(start_positions=((0.0, 1.0), (3.95, 0.0)), start_jitter=0.1))
    # the fixes the message names work
    swarm_env.parallel_env("nominal", num_followers=40, limits=Limits(arena_half_size=15.0))
    swarm_env.parallel_env("nominal", num_followers=40, formation=Formation(shape="grid", spacing=0.5))


def test_followers_must_not_start_in_collision_whatever_the_jitter():
    with pytest.raises(
        ConfigError,
        match=r"vehicles would start closer than limits.collision_distance = 0.3 m: uav_0 "
        r"at \(1, 1\) and uav_1 at \(1.1, 1\) are 0.1 m apart; move "
        r"formation.start_positions apart",
    ):
        SimConfig(num_followers=3, formation=Formation(start_positions=((1, 1), (1.1, 1), (-1, -1))))
    with pytest.raises(ConfigError, match=r"uav_0 at \(0.2, 0\) is 0.2 m from the leader's start \(0, 0\)"):
        SimConfig(formation=Formation(start_positions=((0.2, 0.0), (1.0, 1.0))))
    # vee followers 0 and 2 are 0.707 m apart: with 0.15 m jitter they may start 0.424 m closer, inside 0.3 m
    with pytest.raises(
        ConfigError,
        match=r"\(with start_jitter = 0.15 m two followers may start 0.424 m closer, a "
        r"follower and the leader 0.212 m\): uav_0 at .* and uav_2 at .* are "
        r"0.707 m apart; increase formation.spacing, reduce "
        r"formation.start_jitter",
    ):
        SimConfig(num_followers=3, formation=Formation(start_jitter=0.15))
    SimConfig(num_followers=3, formation=Formation(start_jitter=0.1))
    SimConfig(
        num_followers=3,
        formation=Formation(start_positions=((1, 1), (1.1, 1), (-1, -1))),
        limits=Limits(collision_distance=0.0),
    )


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_shipped_scenarios_construct_and_start_inside_the_arena_without_collisions(name):
    cfg = SCENARIOS[name]
    assert swarm_env.make_scenario(name, **{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)}) == cfg
    sim = SwarmSim(cfg, num_envs=8)
    sim.reset(seed=0)
    assert sim.alive.all(), sim.status_names()
    xy = sim.state[..., :2]
    assert (np.abs(xy) < cfg.limits.arena_half_size).all()


def test_random_scenarios_with_more_followers_still_construct():
    for n in (3, 4, 8):
        swarm_env.make_scenario("random_faults", num_followers=n)
        swarm_env.make_scenario("severe_faults", num_followers=n)


def test_config_error_is_a_value_error_and_names_class_and_field():
    assert issubclass(ConfigError, ValueError)
    with pytest.raises(ValueError, match=r"^Limits.ceiling must be a positive finite number <= 10000 \[m\], got -1$"):
        Limits(ceiling=-1)


def test_design_error_moved_to_agents_and_the_old_names_warn():
    import subprocess
    import sys

    from agents.errors import DesignError

    with pytest.warns(DeprecationWarning, match=r"swarm_env.DesignError moved to agents.errors.DesignError"):
        assert swarm_env.DesignError is DesignError
    with pytest.warns(DeprecationWarning, match=r"swarm_env.errors.DesignError moved to agents.errors.DesignError"):
        from swarm_env.errors import DesignError as old
    assert (
        old is DesignError and issubclass(DesignError, swarm_env.SwarmEnvError) and issubclass(DesignError, ValueError)
    )
    # the lazy import happens on access only: swarm_env alone never imports agents
    code = "import sys, swarm_env, swarm_env.errors; print('agents' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
