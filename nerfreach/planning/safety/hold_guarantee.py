"""The hold's guarantee for an MPC: its envelope from the error sets in use, and the refusal
of settings and error sets for which the hold's clip can act (DESIGN §6).

``hold_envelope_of`` is the envelope of an MPC's position hold: its start set is ``E(t_N)``
of the error sets in use, and its measurement and actuation errors are those sets' E0 and W
(one source). The bound assumes that the clip never acts (``HoldEnvelope.saturation_free``)
and that the controller ticks every period; ``check_hold_saturation`` refuses configurations
for which the clip can act (``MpcProblem`` calls it with its error sets, and
``check_settings_hold`` with the settings' own boxes, as a scenario's resolution does), so
every accepted configuration has a hold whose envelope holds.
"""

from __future__ import annotations

import numpy as np

from nerfreach.errors import NerfreachError
from nerfreach.planning.safety.hold import HoldEnvelope, hold_envelope
from nerfreach.planning.settings import MpcSettings
from nerfreach.reach import ErrorSets

__all__ = [
    "check_hold_saturation",
    "check_settings_hold",
    "hold_envelope_of",
]


def hold_envelope_of(settings: MpcSettings, error_sets: ErrorSets) -> HoldEnvelope:
    """The envelope of an MPC's position hold: started from ``E(t_N)`` of ``error_sets`` (plus
    the rest tolerance on v_N), with the sets' E0 (per-tick measurement error, largest
    ``|n_i|`` of the position and of the velocity part) and W (largest ``|w_i|``)."""
    s = settings
    N = s.horizon
    axes = np.vstack([np.eye(3), -np.eye(3)])
    position = np.asarray(error_sets.position_support(axes), dtype=float).reshape(N + 1, 6)
    r_p = np.maximum(position[N, :3], position[N, 3:])
    lifted = np.hstack([np.zeros((6, 3)), axes])  # velocity directions in [p; v]
    velocity = np.asarray(error_sets.support(lifted), dtype=float).reshape(N + 1, 6)
    r_v = np.maximum(velocity[N, :3], velocity[N, 3:])
    E0, W = error_sets.estimation_error, error_sets.actuation_error
    measured = np.maximum(np.abs(np.asarray(E0.lower)), np.abs(np.asarray(E0.upper)))
    actuation = float(np.max(np.maximum(np.abs(np.asarray(W.lower)), np.abs(np.asarray(W.upper)))))
    stiffness, damping = s.hold_gains
    return hold_envelope(
        stiffness,
        damping,
        s.time_step,
        r_p,
        r_v + s.rest_tolerance,
        actuation,
        float(np.max(measured[:3])),
        float(np.max(measured[3:])),
        max_input=s.nominal_acceleration,
    )


def check_hold_saturation(envelope: HoldEnvelope, settings: MpcSettings, source: str) -> None:
    """A one-line ``NerfreachError`` naming the settings when the hold's command can reach the
    clip ``u_max − w_max`` (then its envelope is not a bound). ``source``: where the errors
    came from (for the message)."""
    if envelope.saturation_free:
        return
    s = settings
    raise NerfreachError(
        f"MpcSettings: the fallback's position hold can saturate with {source} (command bound "
        f"{float(np.max(envelope.input_bound)):.3g} > max_acceleration − actuation_error = "
        f"{s.nominal_acceleration:.3g}; max_acceleration={s.max_acceleration}, "
        f"actuation_error={s.actuation_error}, estimation_error_position="
        f"{s.estimation_error_position}, estimation_error_velocity={s.estimation_error_velocity}, "
        f"hold_stiffness={s.hold_stiffness}, horizon={s.horizon}): use smaller error boxes, a "
        "larger max_acceleration or a smaller hold_stiffness"
    )


def check_settings_hold(settings: MpcSettings) -> HoldEnvelope:
    """The hold's envelope under the settings' own error boxes (``default_error_sets``); a
    one-line ``NerfreachError`` (``check_hold_saturation``) when its clip can act."""
    envelope = hold_envelope_of(settings, settings.default_error_sets())
    check_hold_saturation(envelope, settings, "the settings' error boxes")
    return envelope
