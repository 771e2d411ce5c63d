"""The player core (fmus/common/player.py) against the exact game solve and its bounds."""
from __future__ import annotations

import numpy as np
import pytest

from fmus.common.errors import ParameterError
from fmus.common.player import PlayerCore, PlayerParams
from game_reference import Q_A_MAX, Q_D_MAX, gain, ref_coupled


# ------------------------------------------------------------------ player core
def test_player_torque_is_minus_gain_times_tracking_error():
    x = np.array([0.01, 0.02, -0.03, 0.4, 0.05, -0.1])
    x_ref = np.array([0.0, 0.005, 0.02, 1.0, 0.0, 0.0])
    ada, drv = PlayerCore("A"), PlayerCore("D")
    for alpha in (0.0, 0.37, 1.0):
        r_A, r_D = ref_coupled((1 - alpha) * Q_A_MAX, alpha * Q_D_MAX)
        u_A, u_D = -gain(r_A) @ (x - x_ref), -gain(r_D) @ (x - x_ref)
        assert ada.torque(1.0, x, x_ref, alpha) == pytest.approx(u_A, rel=1e-7, abs=1e-12)
        assert drv.torque(1.0, x, x_ref, alpha) == pytest.approx(u_D, rel=1e-7, abs=1e-12)


def test_player_rejects_bad_parameters_and_alpha():
    with pytest.raises(ParameterError, match="R_A"):
        PlayerCore("A", PlayerParams(R_A=0.0))
    with pytest.raises(ParameterError, match="T_horizon"):
        PlayerCore("A", PlayerParams(T_horizon=-1.0))
    with pytest.raises(ParameterError, match=r"Q_D_max\[psi\]"):
        PlayerCore("A", PlayerParams(Q_D_max=(0, 0, -1.0, 0, 0, 0)))
    with pytest.raises(ParameterError, match="alpha"):
        PlayerCore("D").torque(0.0, np.zeros(6), np.zeros(6), 1.5)
    with pytest.raises(ParameterError, match="schedule"):
        PlayerCore("D", PlayerParams(solver=2))


def test_player_scheduled_rejects_adaptive_transition():
    from fmus.common.transition import TransitionParams
    with pytest.raises(ParameterError, match="adaptive"):
        PlayerCore("D", PlayerParams(solver=2), transition=TransitionParams(strategy=5))


def test_scheduled_step_transition_map_ends_at_t_S():
    """The step transition gives the driver full authority from t_S on, so its schedule has one
    breakpoint and its map ends at t_S: at every later time the gains are those of the driver
    alone with full authority over the whole horizon (the independent solve_ivp reference),
    and before it they anticipate the step."""
    from fmus.common.player import transition_schedule
    from fmus.common.transition import TransitionParams

    step = TransitionParams(strategy="step", t_S=2.0, t_E=6.0)
    schedule, breakpoints = transition_schedule(step)
    assert breakpoints == (2.0,)
    assert transition_schedule(TransitionParams(strategy="linear", t_S=2.0, t_E=6.0))[1] == (2.0, 6.0)
    core = PlayerCore("D", PlayerParams(solver=2), transition=step)
    T = core.params.T_horizon
    assert (core.schedule_map.t_lo, core.schedule_map.t_hi) == (2.0 - T, 2.0)
    r_A, r_D = ref_coupled(0 * Q_A_MAX, Q_D_MAX)  # alpha = 1 over the whole horizon
    for t in (2.0, 3.1, 5.99, 6.0, 9.0):
        K_A, K_D = core.schedule_map(t)
        assert not np.any(K_A)
        assert np.abs(K_D - gain(r_D)).max() <= 1e-7 * np.abs(gain(r_D)).max(), t
    # the step inside the horizon: the exact scheduled solve, each gain measured against at
    # least 1 % of its size with full authority (the map's measure: the ADAS's gain fades to 0)
    floor_A = 1e-2 * np.abs(gain(ref_coupled(Q_A_MAX, 0 * Q_D_MAX)[0])).max()
    floor_D = 1e-2 * np.abs(gain(r_D)).max()
    for t in (2.0 - 0.7 * T, 1.5, 1.99):
        r_A, r_D = ref_coupled(Q_A_MAX, Q_D_MAX, alpha_of=schedule, t0=t, breaks=breakpoints)
        K_A, K_D = core.schedule_map(t)
        for K, r, floor in ((K_A, r_A, floor_A), (K_D, r_D, floor_D)):
            assert np.abs(K - gain(r)).max() <= 1e-7 * max(np.abs(gain(r)).max(), floor), t


def test_infinite_game_without_a_solution_at_alpha_0_names_the_adas_weights():
    """A drawn game (tests/reliability/test_properties.py): the ADAS weights yaw rate and
    steering rate only (its lateral-position weight 7.8e-261 is taken as 0, below 1e-15 of the
    game's largest), so at alpha = 0, where it acts alone, y's integrator is seen by nobody and
    the infinite-horizon game has no stabilising solution; the map cannot resolve the limit
    there, so the game is refused at once, naming that weight (not when the run reaches alpha = 0)."""
    from fmus.common.errors import GameSolverError
    from fmus.common.player import PlayerCore, PlayerParams
    from fmus.common.vehicle_data import VehicleParams

    veh = VehicleParams(M=1496.8639464269995, Jz=3563.870378690725, lf=1.2552164720199703, lr=1.115193985061947,
                        Cf=77609.52461962531, Cr=150000.0, i_s=29.94393437994278, Js=0.029331545223703487,
                        Cs=0.7164102564102565, Ds=2.918098434528248e-150, v=47.99617506037344)
    params = PlayerParams(vehicle=veh, Q_A_max=(1.8e-140, 37.94635004759043, 0.0, 7.8e-261, 0.0, 37.41540580853551),
                          Q_D_max=(0.0, 13.8272058961759, 1.3e-60, 1.9, 28.31506863849385, 12.261070915436271),
                          R_A=0.05, R_D=0.5, T_horizon=0.92, solver=1)
    with pytest.raises(GameSolverError) as info:
        PlayerCore("A", params)
    message = str(info.value)
    assert "\n" not in message and "alpha = 0" in message and "Q_A_max[y]" in message and "Q_D_max" not in message


def test_negligible_weights_are_zero():
    """A weight below 1e-15 of the game's largest changes no gain (it is below rounding):
    the game takes it as 0, so the map of the receding horizon is the one of the exact zero."""
    from fmus.common.game import Game
    from game_reference import A, B

    tiny = Game(A, B, B, np.diag([1e-200, 0, 0, 5.0, 0, 0]), np.diag([0, 0, 20.0, 4.0, 3e-17, 0]), 1.0, 1.0, 1.5)
    zero = Game(A, B, B, np.diag([0, 0, 0, 5.0, 0, 0]), np.diag([0, 0, 20.0, 4.0, 0, 0]), 1.0, 1.0, 1.5)
    assert np.array_equal(tiny.Q_A_max, zero.Q_A_max) and np.array_equal(tiny.Q_D_max, zero.Q_D_max)
    for a in (0.0, 0.4, 1.0):
        for K, K0 in zip(tiny.gains(a), zero.gains(a)):
            assert np.array_equal(K, K0)
