"""Whether an estimated trajectory is physically plausible: what the end of a run warns about.

A registration that slipped into a wrong minimum shows in the trajectory as a jump: a speed or
a turn rate between two sweeps that the platform cannot reach (``slam.max_speed_mps``,
``slam.max_turn_rate_rad_s``). Said plainly, so a wrong trajectory is never silent.
"""

from __future__ import annotations

import numpy as np

from rugslam.types import NS_PER_S, Trajectory


def implausible_motion(trajectory: Trajectory, max_speed_mps: float, max_turn_rate_rad_s: float) -> list[str]:
    """One line per kind of implausible motion found (empty when none)."""
    if len(trajectory) < 2:
        return []
    dt = np.diff(trajectory.stamps_ns) / NS_PER_S
    ok = dt > 0
    poses = trajectory.poses
    step = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    R_rel = np.einsum("nji,njk->nik", poses[:-1, :3, :3], poses[1:, :3, :3])  # R_k^T R_k+1
    cos = np.clip((np.trace(R_rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    speed = np.where(ok, step / np.where(ok, dt, 1.0), 0.0)
    turn = np.where(ok, np.arccos(cos) / np.where(ok, dt, 1.0), 0.0)
    out = []
    fast = np.flatnonzero(speed > max_speed_mps)
    if len(fast):
        out.append(
            f"implausible trajectory: {len(fast)} sweep(s) move faster than {max_speed_mps:g} m/s "
            f"(up to {speed.max():.1f} m/s, first after sweep {fast[0]})"
        )
    spun = np.flatnonzero(turn > max_turn_rate_rad_s)
    if len(spun):
        out.append(
            f"implausible trajectory: {len(spun)} sweep(s) turn faster than {max_turn_rate_rad_s:g} rad/s "
            f"(up to {turn.max():.1f} rad/s, first after sweep {spun[0]})"
        )
    return out
