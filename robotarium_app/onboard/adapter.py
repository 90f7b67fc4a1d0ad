"""Both Robotarium API generations behind one interface: every difference in one place.

| what | 2020 release (package registry) | 2.1.0 (the testbed now) |
| --- | --- | --- |
| constructor | positional or keyword | keyword only (+ skip_initialization); drives |
| | | the robots to initial_conditions first |
| end of script | call_at_scripts_end() | debug() |
| figure, axes | r.figure, r.axes | r._fig, r._axes_handle |
| time step | r.time_step | r.TIME_STEP |
| arena | r.boundaries = [x0, y0, width, height] | r.BOUNDARIES = [xmin, xmax, ymin, ymax] |
| error counts | r._errors["boundary"], | r._errors["robots_outside_boundaries"], |
| (ERROR_KEYS) | ["collision"], ["actuator"] | ["robots_too_close"], |
| | | ["exceeded_actuator_limits"] |
| counted | per robot outside, per pair at | per step with a robot outside, per pair |
| | centres <= robot_diameter (0.11 m), | at points 0.025 m ahead <= 0.135 m, per |
| | per step over the wheel limit | step over the wheel limit |

The 2020 release's figure code fails under matplotlib >= 3.8 (it passes positional
arguments to RegularPolygon): `open_robotarium` then carries on without a figure and says
so. Its error counts live in a dict that is the mutable default argument of `_validate`,
shared by every Robotarium object of the process: counts are relative to this object's.
"""

from __future__ import annotations

import numpy as np

from .planner import Arena

# Each error the simulator counts, under its key in both generations' `_errors` (2020:
# rps/robotarium_abc.py `_validate`; 2.1.0: the same function and `Robotarium.debug`).
ERROR_KEYS = {"boundary": ("boundary", "robots_outside_boundaries"),
              "collision": ("collision", "robots_too_close"),
              "actuator": ("actuator", "exceeded_actuator_limits")}


class Robot:
    """The M robots of a Robotarium object as one joint system (poses [3 M], commands
    [2 M], robot by robot), with the API differences hidden."""

    def __init__(self, r, figure_note=""):
        self.r = r
        self.M = int(r.number_of_robots)
        self.figure_note = figure_note
        self._pose = None      # get_poses() may be called once per step(): cached
        shared = self._shared_counts()
        if shared is not None:  # so that this object's end-of-script print counts its own run
            shared.clear()
        self._baseline = self._raw_counts(shared=True)

    # -- constants ---------------------------------------------------------------
    @property
    def time_step(self) -> float:
        return float(getattr(self.r, "TIME_STEP", None) or self.r.time_step)

    @property
    def arena(self) -> Arena:
        if hasattr(self.r, "BOUNDARIES"):
            xmin, xmax, ymin, ymax = self.r.BOUNDARIES
        else:
            x0, y0, w, h = self.r.boundaries
            xmin, xmax, ymin, ymax = x0, x0 + w, y0, y0 + h
        return Arena(float(xmin), float(xmax), float(ymin), float(ymax))

    @property
    def axes(self):
        """The simulator's axes (projected on the arena floor), or None without a figure."""
        if not getattr(self.r, "show_figure", False):
            return None
        ax = getattr(self.r, "_axes_handle", None)
        if ax is None:
            ax = getattr(self.r, "axes", None)
        return ax if hasattr(ax, "plot") else None

    # -- the loop ----------------------------------------------------------------
    def pose(self) -> np.ndarray:
        """The poses (x_1, y_1, theta_1, ..., theta_M) [3 M] since the last step
        (get_poses() once per step)."""
        if self._pose is None:
            poses = np.asarray(self.r.get_poses(), dtype=float)[:, : self.M]
            self._pose = poses.T.reshape(-1).copy()
        return self._pose.copy()

    def command(self, V):
        """Body velocities (v_1, omega_1, ..., v_M, omega_M) [2 M] for the next step."""
        V = np.asarray(V, dtype=float).reshape(self.M, 2)
        self.r.set_velocities(np.arange(self.M), V.T.copy())

    def step(self):
        if self._pose is None:      # the API wants get_poses() before every step()
            self.pose()
        self.r.step()
        self._pose = None

    def _shared_counts(self):
        """The 2020 release's error counts, which every object of the process adds to (a
        default argument of `_validate`), or None."""
        defaults = getattr(getattr(self.r, "_validate", None), "__defaults__", None) or ()
        return next((d for d in defaults if isinstance(d, dict)), None)

    def _raw_counts(self, shared=False) -> dict:
        errors = getattr(self.r, "_errors", None) or {}
        if shared:
            errors = self._shared_counts() or errors
        return {k: sum(int(errors.get(key, 0)) for key in keys)
                for k, keys in ERROR_KEYS.items()}

    def error_counts(self) -> dict:
        """The simulator's own error counts since this object was opened."""
        now = self._raw_counts()
        return {k: now[k] - self._baseline[k] if now[k] >= self._baseline[k] else now[k]
                for k in now}

    def finish(self):
        """The end-of-script call of this API generation."""
        if hasattr(self.r, "debug"):
            self.r.debug()
        else:
            self.r.call_at_scripts_end()


def open_robotarium(initial_pose, show_figure=True, sim_in_real_time=False, module=None) -> Robot:
    """Create the Robotarium object for robots at `initial_pose` [3] (one robot) or [M, 3]
    on either API.

    module: the `rps.robotarium` module (default: imported here).
    """
    if module is None:
        import rps.robotarium as module
    ic = np.atleast_2d(np.array(initial_pose, dtype=float)).T.copy()
    kwargs = dict(number_of_robots=ic.shape[1], sim_in_real_time=sim_in_real_time,
                  initial_conditions=ic)
    try:
        return Robot(module.Robotarium(show_figure=show_figure, **kwargs))
    except TypeError as exc:
        if not show_figure:
            raise
        import matplotlib.pyplot as plt
        plt.close("all")
        note = (f"the simulator could not build its figure ({type(exc).__name__}: {exc}); "
                f"carrying on without a figure")
        print(f"note: {note}")
        return Robot(module.Robotarium(show_figure=False, **kwargs), note)
