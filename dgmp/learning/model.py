"""The learned task model and its cost metric H(θ, t) (Sec. 3.1.2).

:func:`learn` turns demonstrations into time-dependent means and covariances of the motion
features (features -> iterative weighted DTW -> statistics); :meth:`TaskModel.cost` maps them
into an execution scene by the landmark poses found there and returns the cost metric

    H(θ, t) = (θ - θ̂_t)ᵀ W_t^θ (θ - θ̂_t)
              + Σ_j (K(θ) - (R_j x̂_t^(j) + o_j))ᵀ (R_j Σ̂_t^(j) R_jᵀ)⁻¹ (K(θ) - (R_j x̂_t^(j) + o_j)),

with K(θ) the tracked tool points from forward kinematics (stacked, 3P values) and (R_j, o_j)
landmark j's landmark-to-world pose in the execution scene. Since R_j is orthogonal the landmark
term equals ``(R_jᵀ (K(θ) - o_j) - x̂_t^(j))ᵀ Σ̂_t^(j)⁻¹ (R_jᵀ (K(θ) - o_j) - x̂_t^(j))``, which
is how :class:`CostMetric` evaluates it (the tool points mapped into each landmark frame, one
inverse covariance per slot and landmark, precomputed at learning time).

Regularisation
--------------
With N = 6 or 7 demonstrations the covariance of a 6-D feature is singular or nearly so, and
exactly singular where the demonstrations agree (the hand-to-tip distance of the rigid spoon
never varies). Before inverting, every block's covariance is regularised by
:func:`dgmp.learning.align.regularize`::

    Σ_reg = Σ̂ + (ridge · trace(Σ̂)/d + floor²) I,        W = Σ_reg⁻¹,

the same regulariser the alignment loop uses for its DTW weights. The defaults and why:

``joint_floor = 0.01`` rad (0.6°)
    No joint direction is trusted to better than 0.6°. Kinesthetic demonstrations do not repeat
    joint angles that well (the synthetic sugar demonstrations of the tests spread 0.1-0.4 rad
    in their free directions), so where demonstrations vary the floor changes the variance by
    1 % or less; where they agree it caps the joint weight at 10⁴ rad⁻², so a 0.1 rad deviation
    costs about 100 instead of an unbounded amount.
``point_floor = 0.002`` m
    The tool points are computed by forward kinematics from recorded joint angles and then
    resampled by the alignment: a one-slot timing error at 0.1 m/s and 50 Hz is 2 mm. The floor
    keeps that alignment noise from looking like a task constraint, and it is small against the
    centimetre-scale spread of the free directions (the sugar demonstrations' carrying height
    spans +-3 cm), so it does not hide them. It caps a coordinate's weight at 2.5·10⁵ m⁻²: a
    1 cm deviation in a direction where all demonstrations agree costs 25 per landmark frame.
``ridge = 1e-3``
    A relative lift of every eigenvalue by 0.1 % of the block's mean variance at that slot. It
    bounds the condition number of Σ_reg by about ``1 + d/ridge`` when the floors are
    negligible; with the floors above it only takes over for blocks whose mean standard
    deviation exceeds about 30 floors (0.3 rad, 6 cm).

Measured on the synthetic sugar demonstrations of the tests (7 demonstrations, level carry at
heights spread over +-3 cm): raising the carried spoon 3 cm costs ΔH ≈ 7-15 whatever the floors
(point floor 1-10 mm, joint floor 5-20 mrad), so the floors do not dominate where the
demonstrations vary. Tilting it 20° costs ΔH ≈ 800-1400 with the defaults; there the
demonstrations agree to well under 1 mm, so the point floor sets the price (1900-2600 at 1 mm,
360-1000 at 5 mm, 290-980 at 1 cm, where the joint term takes over): it stays finite, and at
any of these floors the tilt costs far more than the raise. ``tests/test_model.py`` checks
that the weights never exceed 1/floor², that where a direction's spread is >= 5 floors
regularising changes its variance by < 5 %, and the tilt-versus-raise property.

References
----------
Ye, G. and Alterovitz, R., "Demonstration-Guided Motion Planning", Sec. 3.1.2, Eq. for H.
"""

from __future__ import annotations

import copy
import math
import time
import zipfile
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dgmp import ENGINES, check_engine, files
from dgmp.learning import align, features
from dgmp.problem import edge_term_sums
from dgmp.world import robot

__all__ = ["LearnOptions", "TaskModel", "CostMetric", "default_landmarks", "learn", "phase_slots", "phase_spans",
           "MODEL_FORMAT", "ENGINES"]

MODEL_FORMAT = "dgmp-task-model/1"
"""Marker stored in every model file; :meth:`TaskModel.load` refuses files without it."""


@dataclass(frozen=True)
class LearnOptions:
    """Options of the learning phase.

    Attributes
    ----------
    landmarks : tuple of str or None
        Landmarks used as local frames, in order; None uses the robot's ``torso``
        (:data:`dgmp.learning.features.ROBOT_LANDMARKS`, the paper's landmark 1) followed by every
        landmark of the first demonstration (in the order of its sidecar).
    max_rounds : int
        Maximum rounds of the alignment loop, the Euclidean round included (Sec. 3.1.2,
        "loop until the result converges").
    tol : float
        Convergence threshold of the alignment loop: stop when the mean change of the warps
        g_i since the previous round is at most ``tol`` slots (``align.align``'s ``tol``).
        A quarter slot: on 7 synthetic sugar demonstrations of ~500 samples the mean change
        falls 2.5, 1.0, 0.5, 0.3 slots in rounds 2-5 and then jitters at 0.1-0.3 slots (the
        discrete DTW path moving by single cells as the weights change), so 0.25 converges in
        6-8 rounds while align's default 0.1 often runs all 10 rounds without converging, for a
        sub-slot difference in the alignment.
    ridge : float
        Relative ridge added to each covariance, as a fraction of its mean variance (see the
        module docstring).
    joint_floor : float
        Standard-deviation floor for joint angles, radians.
    point_floor : float
        Standard-deviation floor for tool-point coordinates, metres.
    """

    landmarks: tuple[str, ...] | None = None
    max_rounds: int = 10
    tol: float = 0.25
    ridge: float = 1e-3
    joint_floor: float = 0.01
    point_floor: float = 0.002

    def __post_init__(self):
        if int(self.max_rounds) != self.max_rounds or self.max_rounds < 1:
            raise ValueError(f"max_rounds: expected a positive integer, got {self.max_rounds!r}")
        for name in ("tol", "ridge"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {v!r}")
        for name in ("joint_floor", "point_floor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {v!r}")
        if self.landmarks is not None:
            object.__setattr__(self, "landmarks", tuple(self.landmarks))


@dataclass
class TaskModel:
    """Time-dependent means and covariances of the motion features of one task.

    Attributes
    ----------
    tool : str
        Tool whose points are tracked (``"spoon"`` or ``"towel"``).
    landmarks : tuple of str
        Landmark names, one feature block each after the joint-angle block; robot landmarks
        (:data:`dgmp.learning.features.ROBOT_LANDMARKS`) among them move with the configuration.
    mean : ndarray, shape (T, D)
        ``[θ̂_t, x̂_t^(1), ..., x̂_t^(M)]``, the means per aligned time slot (radians, then
        metres in each landmark's frame); ``D = 6 + 3 P M``.
    cov : list of ndarray, each shape (T, d_k, d_k)
        Unbiased sample covariances Σ̂_t^(k) per feature block (joint angles first).
    weight : list of ndarray, each shape (T, d_k, d_k)
        Inverses of the regularised covariances, the W of Eq. (H).
    dt : float
        Seconds per aligned time slot (the mean demonstration duration divided by T - 1).
    rounds : int
        Alignment rounds run.
    converged : bool
        Whether the alignment loop stopped because the alignment stopped changing.
    learn_seconds : float
        Wall time of :func:`learn`, seconds.
    ridge : float
        Relative ridge used for ``weight``.
    floors : tuple of float
        Standard-deviation floor of each block (radians, then metres).
    aligned : ndarray, shape (N, T, D), optional
        The aligned feature trajectories of the N demonstrations.
    taus : ndarray, shape (N, T), optional
        Fractional sample index of demonstration i read at each slot (the inverse of g_i).
    demo_names : tuple of str
        Names of the demonstrations, in the order of ``aligned``.
    history : list of align.RoundRecord
        One record per alignment round.
    """

    tool: str
    landmarks: tuple[str, ...]
    mean: np.ndarray
    cov: list
    weight: list
    dt: float
    rounds: int = 0
    converged: bool = False
    learn_seconds: float = 0.0
    ridge: float = LearnOptions.ridge
    floors: tuple = ()
    aligned: np.ndarray | None = None
    taus: np.ndarray | None = None
    demo_names: tuple = ()
    history: list = field(default_factory=list)

    @property
    def T(self) -> int:
        """Number of aligned time slots."""
        return self.mean.shape[0]

    @property
    def blocks(self) -> list[slice]:
        """Feature-block slices over D (joint angles, then one per landmark)."""
        return features.feature_blocks(len(robot.TOOLS[self.tool].points), len(self.landmarks))

    @property
    def means(self) -> list[np.ndarray]:
        """Per-block means ``x̂_t^(k)``: list of (T, d_k) arrays (joint angles first)."""
        return [self.mean[:, b] for b in self.blocks]

    @property
    def covs(self) -> list[np.ndarray]:
        """Per-block sample covariances ``Σ̂_t^(k)`` (the same list as ``cov``)."""
        return self.cov

    @property
    def joint_mean(self) -> np.ndarray:
        """θ̂_t, shape (T, 6), radians."""
        return self.mean[:, self.blocks[0]]

    @property
    def joint_cov(self) -> np.ndarray:
        """Regularised joint-space covariances, shape (T, 6, 6), rad²: the inverse of W^θ."""
        return np.linalg.inv(self.weight[0])

    def cost(self, scene, engine: str = "fast") -> "CostMetric":
        """The cost metric H for an execution scene (Sec. 3.1.2).

        Parameters
        ----------
        scene : Scene or mapping of str to Pose
            A scene (its ``landmarks`` are used) or the landmark poses themselves; must hold
            every scene landmark of the model (the robot's torso is placed by θ).
        engine : str
            ``"fast"`` (compiled kernels) or ``"reference"`` (NumPy only); see
            :class:`CostMetric`.

        Returns
        -------
        CostMetric
        """
        landmarks = scene.landmarks if hasattr(scene, "landmarks") else scene
        return CostMetric(self, landmarks, engine=engine)

    # ------------------------------------------------------------------ files

    def save(self, path: str | Path) -> Path:
        """Write the model to an ``.npz`` file, atomically (temporary file, then rename).

        Everything is stored, so :meth:`load` gives back an equal model (arrays bit for bit).

        Returns
        -------
        Path
            The written path.
        """
        path = Path(path)
        arrays = {"format": np.str_(MODEL_FORMAT), "tool": np.str_(self.tool),
                  "landmarks": np.array(self.landmarks, dtype=str).reshape(-1),
                  "mean": self.mean, "dt": np.float64(self.dt), "rounds": np.int64(self.rounds),
                  "converged": np.bool_(self.converged),
                  "learn_seconds": np.float64(self.learn_seconds), "ridge": np.float64(self.ridge),
                  "floors": np.array(self.floors, dtype=float).reshape(-1),
                  "demo_names": np.array(self.demo_names, dtype=str).reshape(-1)}
        for k, (c, w) in enumerate(zip(self.cov, self.weight)):
            arrays[f"cov{k}"] = c
            arrays[f"weight{k}"] = w
        if self.aligned is not None:
            arrays["aligned"] = self.aligned
        if self.taus is not None:
            arrays["taus"] = self.taus
        for name in _HISTORY_FIELDS:
            arrays[f"history_{name}"] = np.array([getattr(r, name) for r in self.history],
                                                 dtype=str if name == "metric" else float)
        with files.atomic_path(path, ".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "TaskModel":
        """Read a model written by :meth:`save`.

        Raises
        ------
        ValueError
            Naming the file (and the field) if it cannot be read, is not a dgmp model, or its
            arrays are inconsistent.
        """
        path = Path(path)
        try:
            with open(path, "rb") as fh:
                magic = fh.read(6)
        except OSError as exc:
            raise ValueError(f"{path}: cannot read model file: {exc.strerror or exc}") from None
        if not magic.startswith(b"PK\x03\x04") and not magic.startswith(b"\x93NUMPY"):
            raise ValueError(f"{path}: not a dgmp model file (not an .npz archive: it starts "
                             f"with {magic!r}; write one with 'dgmp learn')")
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a readable model file ({exc})") from None
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise ValueError(f"{path}: not a dgmp model file (a plain .npy array, expected an .npz "
                             f"archive written by TaskModel.save)")
        with z:
            try:
                return cls._from_arrays(path, z)
            except (KeyError, TypeError, IndexError, ValueError, OSError, EOFError,
                    zipfile.BadZipFile, zlib.error) as exc:      # the last four: a damaged archive
                if isinstance(exc, ValueError) and str(exc).startswith(str(path)):
                    raise
                raise ValueError(f"{path}: not a valid dgmp model ({exc})") from None

    @classmethod
    def _from_arrays(cls, path: Path, z) -> "TaskModel":
        """Build and validate a model from the arrays of an open ``.npz`` file."""
        fmt = str(z["format"]) if "format" in z.files else None
        if fmt != MODEL_FORMAT:
            raise ValueError(f"{path}: field 'format' is {fmt!r}, expected {MODEL_FORMAT!r} "
                             f"(not a dgmp model file)")
        for key in ("tool", "landmarks", "mean", "dt", "cov0", "weight0"):
            if key not in z.files:
                raise ValueError(f"{path}: missing field '{key}'")
        tool = str(z["tool"])
        if tool not in robot.TOOLS:
            raise ValueError(f"{path}: field 'tool' is {tool!r}, expected one of {sorted(robot.TOOLS)}")
        landmarks = tuple(str(s) for s in z["landmarks"])
        mean = z["mean"]
        blocks = features.feature_blocks(len(robot.TOOLS[tool].points), len(landmarks))
        D = blocks[-1].stop
        if mean.ndim != 2 or mean.shape[1] != D or mean.shape[0] < 1:
            raise ValueError(f"{path}: field 'mean' has shape {mean.shape}, expected (T, {D})")
        if not np.all(np.isfinite(mean)):
            raise ValueError(f"{path}: field 'mean' contains NaN or infinite values")
        T = mean.shape[0]
        cov, weight = [], []
        for k, b in enumerate(blocks):
            d = b.stop - b.start
            for name, out in (("cov", cov), ("weight", weight)):
                key = f"{name}{k}"
                if key not in z.files:
                    raise ValueError(f"{path}: missing field '{key}'")
                a = z[key]
                if a.shape != (T, d, d):
                    raise ValueError(f"{path}: field '{key}' has shape {a.shape}, expected {(T, d, d)}")
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"{path}: field '{key}' contains NaN or infinite values")
                out.append(a)
        history = []
        if "history_round" in z.files:
            cols = {n: z[f"history_{n}"] for n in _HISTORY_FIELDS}
            for i in range(len(cols["round"])):
                history.append(align.RoundRecord(
                    int(cols["round"][i]), str(cols["metric"][i]),
                    *(float(cols[n][i]) for n in _HISTORY_FIELDS[2:])))
        get = lambda key, default: z[key] if key in z.files else default  # noqa: E731
        return cls(tool=tool, landmarks=landmarks, mean=mean, cov=cov, weight=weight,
                   dt=float(z["dt"]), rounds=int(get("rounds", 0)),
                   converged=bool(get("converged", False)),
                   learn_seconds=float(get("learn_seconds", 0.0)),
                   ridge=float(get("ridge", LearnOptions.ridge)),
                   floors=tuple(float(f) for f in get("floors", ())),
                   aligned=get("aligned", None), taus=get("taus", None),
                   demo_names=tuple(str(s) for s in get("demo_names", ())), history=history)


_HISTORY_FIELDS = ("round", "metric", "total_cost", "mean_change", "max_change", "seconds")

USER_TERM_STEP = 1e-6
"""Central-difference step of a user term's gradient (:meth:`CostMetric.with_term`), radians."""


class CostMetric:
    """H(θ, t) for one execution scene; call it on a batch of configurations.

    Parameters
    ----------
    model : TaskModel
    landmarks : mapping of str to Pose
        Landmark poses in the execution scene; must contain every scene landmark of the model
        (all but :data:`dgmp.learning.features.ROBOT_LANDMARKS`, whose frames follow θ).
    engine : str
        ``"fast"`` (default): :meth:`__call__` and :meth:`edge_sums` run the compiled kernels
        of :mod:`dgmp.fast.cost`; ``"reference"``: :meth:`__call__` is ``terms(Q, t).sum(1)``
        and :meth:`edge_sums` sums it over each edge's interpolated configurations, NumPy
        only. The two agree to rounding (``tests/test_engines.py``). :data:`ENGINES`.

    User terms
    ----------
    :meth:`with_term` adds a cost term of one's own, ``fn(Q, t) -> (N,)`` (Q (N, 6) radians,
    t (N,) int slots, values finite and >= 0): H becomes the paper's H plus the term, in both
    engines (the fast engine evaluates its compiled part and adds the Python terms, also on
    the interpolated configurations of every edge). :meth:`terms` gets one column per user
    term after the landmark columns. A scalar term has no residual of its own, so
    :meth:`linearize` gives it the block r = √f (N, 1) with weight 1 and Jacobian
    J = ∇f / (2√f) (0 where f = 0), ∇f by central differences (step :data:`USER_TERM_STEP`):
    then rᵀr = f and 2 Jᵀ r = ∇f, so the Gauss-Newton steps of the guiding path
    (:mod:`dgmp.planning.guide`) see the term's value and gradient, and its curvature as
    ∇f ∇fᵀ / (4 f), exact when f is the square of an affine function of θ. ``fn`` is called
    on read-only arrays, must accept angles up to USER_TERM_STEP outside the joint limits, and
    must be picklable (a module-level function) for problems sent to worker processes.

    Attributes
    ----------
    model : TaskModel
    engine : str
        ``"fast"`` or ``"reference"``.
    user_terms : tuple of (str, callable)
        The terms added by :meth:`with_term`, in order (empty: the paper's H).
    T : int
        Number of time slots; valid t are 0 .. T-1.
    scene_landmarks : tuple of str
        The model's landmarks placed by the scene, in the model's order.
    R : ndarray, shape (S, 3, 3)
        Their landmark-to-world rotations in the execution scene.
    o : ndarray, shape (S, 3)
        Their origins in the execution scene, metres.

    Raises
    ------
    ValueError
        If the scene lacks a landmark of the model (naming it) or a pose is malformed.
    """

    def __init__(self, model: TaskModel, landmarks: Mapping, engine: str = "fast"):
        self.engine = check_engine(engine)
        self.user_terms = ()
        self.scene_landmarks = features.scene_landmarks(model.landmarks)
        missing = [n for n in self.scene_landmarks if n not in landmarks]
        if missing:
            raise ValueError(f"scene landmarks: the model needs {list(self.scene_landmarks)}, "
                             f"the scene lacks {missing}")
        self.model = model
        self.R, self.o = features.scene_frames(landmarks, model.landmarks)
        self.T = model.T
        self._blocks = model.blocks
        self._n_points = len(robot.TOOLS[model.tool].points)

    def with_term(self, fn, name: str) -> "CostMetric":
        """This metric plus a cost term of one's own: H(θ, t) + fn(θ, t) (class docstring).

        Parameters
        ----------
        fn : callable
            ``fn(Q, t) -> (N,)``: Q (N, 6) joint angles in radians (read-only), t (N,) int
            slots; finite values >= 0, in units of H.
        name : str
            The term's name: its column of :meth:`terms` (:attr:`term_names`).

        Returns
        -------
        CostMetric
            A new metric of the same model, scene and engine with the term after this one's
            (this one is unchanged; the compiled arrays of the paper's H, which never hold a
            user term, are shared).

        Raises
        ------
        ValueError
            If ``fn`` is not callable or ``name`` is empty or already a term's name.
        """
        if not callable(fn):
            raise ValueError(f"fn: expected a callable fn(Q, t) -> (N,), got {fn!r}")
        if not isinstance(name, str) or not name:
            raise ValueError(f"name: expected a non-empty string, got {name!r}")
        if name in self.term_names:
            raise ValueError(f"name: {name!r} is already a term (terms {list(self.term_names)})")
        out = copy.copy(self)
        out.user_terms = self.user_terms + ((name, fn),)
        return out

    @property
    def term_names(self) -> tuple[str, ...]:
        """Names of the columns of :meth:`terms`: ``"joints"``, the model's landmarks, then the
        user terms."""
        return ("joints", *self.model.landmarks, *(name for name, _ in self.user_terms))

    @property
    def block_weights(self) -> list[np.ndarray]:
        """The W of each block of :meth:`linearize`: ``model.weight``, then ones (T, 1, 1) per
        user term (``H = Σ_k rᵀ W_k r``)."""
        return list(self.model.weight) + [np.ones((self.T, 1, 1))] * len(self.user_terms)

    def _user_values(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The user terms (N, U) at checked Q (N, 6) and t (N,), each checked (N,) finite >= 0."""
        Q = Q.view()
        Q.flags.writeable = False
        t = np.asarray(t, dtype=np.int64).view()
        t.flags.writeable = False
        out = np.empty((len(Q), len(self.user_terms)))
        for k, (name, fn) in enumerate(self.user_terms):
            v = np.asarray(fn(Q, t), dtype=float)
            if v.shape != (len(Q),):
                raise ValueError(f"term {name!r}: expected shape ({len(Q)},), got {v.shape}")
            if not np.all(np.isfinite(v)) or (v.size and v.min() < 0):
                raise ValueError(f"term {name!r}: expected finite values >= 0, got values in "
                                 f"[{v.min()}, {v.max()}]")
            out[:, k] = v
        return out

    def _user_blocks(self, Q: np.ndarray, t: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """(r, J) of each user term at checked Q (N, 6), t (N,): r = √f (N, 1) and
        J = ∇f / (2√f) (N, 1, 6), ∇f by central differences, J = 0 where f = 0."""
        if not self.user_terms:
            return []
        n, d = Q.shape
        step = USER_TERM_STEP * np.eye(d)
        X = np.concatenate([Q, (Q[:, None] + step).reshape(-1, d),
                            (Q[:, None] - step).reshape(-1, d)])
        v = self._user_values(X, np.concatenate([t, np.repeat(t, d), np.repeat(t, d)]))
        out = []
        for f, fp, fm in zip(v[:n].T, v[n:n + n * d].T, v[n + n * d:].T):
            grad = (fp - fm).reshape(n, d) / (2.0 * USER_TERM_STEP)             # ∇f
            r = np.sqrt(f)[:, None]
            J = np.divide(grad, 2.0 * r, out=np.zeros_like(grad), where=r > 0)  # ∂√f/∂θ
            out.append((r, J[:, None, :]))
        return out

    def _check(self, Q, t):
        Q = np.asarray(Q, float)
        if Q.ndim == 1:
            Q = Q[None, :]
        if Q.ndim != 2 or Q.shape[1] != len(robot.JOINT_NAMES):
            raise ValueError(f"Q: expected shape (N, 6), got {Q.shape}")
        t = np.asarray(t)
        if t.ndim > 1 or (t.ndim == 1 and len(t) != len(Q)):
            raise ValueError(f"t: expected a scalar or shape ({len(Q)},), got {t.shape}")
        if t.size and not np.all(t == np.round(t)):
            raise ValueError("t: time indices must be integers")
        t = np.broadcast_to(t, (len(Q),)).astype(int)
        if t.size and (t.min() < 0 or t.max() >= self.T):
            raise ValueError(f"t: time indices must lie in [0, {self.T - 1}], got "
                             f"[{t.min()}, {t.max()}]")
        return Q, t

    def _local_points(self, Q: np.ndarray) -> np.ndarray:
        """Tool points of each configuration in each landmark frame, (N, M, 3P)."""
        local = features.landmark_points(Q, self.model.landmarks, self.R, self.o, self.model.tool)
        return local.reshape(len(Q), len(self.model.landmarks), -1)

    def residuals(self, Q: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
        """Per-block residuals ``feature(θ) - mean_t``.

        Parameters
        ----------
        Q : ndarray, shape (N, 6)
            Configurations, radians.
        t : ndarray of int, shape (N,) or scalar
            Aligned time slot of each configuration.

        Returns
        -------
        list of ndarray, each shape (N, d_k)
            ``θ - θ̂_t`` (radians), then ``R_jᵀ (K(θ) - o_j) - x̂_t^(j)`` (metres) per landmark
            (for the torso, ``(R_j, o_j)`` the torso's pose at θ), then ``√f`` (N, 1) per user
            term.
        """
        Q, t = self._check(Q, t)
        return self._residuals(Q, t) + [np.sqrt(f)[:, None] for f in self._user_values(Q, t).T]

    def _residuals(self, Q, t):
        mean_t = self.model.mean[t]
        local = self._local_points(Q)
        res = [Q - mean_t[:, self._blocks[0]]]                               # θ - θ̂_t
        for j, b in enumerate(self._blocks[1:]):
            res.append(local[:, j] - mean_t[:, b])                           # R_jᵀ(K - o_j) - x̂_t^(j)
        return res

    def terms(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The terms of H per feature block: the joint term, then one per landmark.

        Parameters
        ----------
        Q : ndarray, shape (N, 6)
            Configurations, radians.
        t : ndarray of int, shape (N,) or scalar
            Aligned time slot of each configuration.

        Returns
        -------
        ndarray, shape (N, M + 1 + U)
            Column 0 ``(θ - θ̂_t)ᵀ W_t^θ (θ - θ̂_t)``, column j the Mahalanobis term of landmark
            j (in the model's landmark order), then one column per user term (:meth:`with_term`;
            names :attr:`term_names`); H is the row sum.
        """
        Q, t = self._check(Q, t)
        M1 = len(self._blocks)
        out = np.empty((len(Q), M1 + len(self.user_terms)))
        for k, (r, W) in enumerate(zip(self._residuals(Q, t), self.model.weight)):
            out[:, k] = np.einsum("ni,nij,nj->n", r, W[t], r)              # rᵀ W_t r, Eq. (H)
        if self.user_terms:
            out[:, M1:] = self._user_values(Q, t)
        return out

    def __call__(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """H(θ, t) for each row (Eq. (H), Sec. 3.1.2).

        Parameters
        ----------
        Q : ndarray, shape (N, 6)
            Configurations, radians.
        t : ndarray of int, shape (N,) or scalar
            Aligned time slot of each configuration.

        Returns
        -------
        ndarray, shape (N,)
            Dimensionless cost, >= 0: ``terms(Q, t).sum(1)`` (the reference engine), or the
            compiled sum of the paper's terms plus the user terms (the fast engine).
        """
        Q, t = self._check(Q, t)
        if self.engine == "reference":
            return self.terms(Q, t).sum(axis=1)                           # Eq. (H), Sec. 3.1.2
        h = self._fast_sum(Q, t)
        if self.user_terms:
            h = h + self._user_values(Q, t).sum(axis=1)
        return h

    # -- fast path of __call__: the value of terms(Q, t).sum(axis=1) to rounding
    # (tests/test_engines.py), one compiled loop per configuration (dgmp.fast.cost).
    def _kernel_args(self) -> tuple:
        """The arrays of :func:`dgmp.fast.cost.h_sum` after Q and t, built once and cached: the
        chain walk and the step after which a walked point is in the torso frame (-1 without
        a torso landmark), the joint block's means (T, 6) and weights (T, 6, 6), and the
        landmark blocks as one quadratic per slot (:func:`dgmp.fast.cost.landmark_quadratic`):
        the scene landmarks' in the world tool points, then the torso's in the torso-frame
        points; weights symmetrised (the kernels read their upper triangles)."""
        args = self.__dict__.get("_fast")
        if args is None:
            from dgmp.fast import cost as fastcost
            names, P = self.model.landmarks, self._n_points
            scene = [j for j, n in enumerate(names) if n not in features.ROBOT_LANDMARKS]
            on_robot = [j for j, n in enumerate(names) if n in features.ROBOT_LANDMARKS]
            M, T = len(scene), self.T
            mean = self.model.mean
            sym = [np.ascontiguousarray(0.5 * (w + w.transpose(0, 2, 1))) for w in self.model.weight]
            tool = robot.get_tool(self.model.tool)
            local_mean = mean[:, self._blocks[0].stop:].reshape(T, len(names), 3 * P)
            parts = []                           # (A, K̂, g, c) of each block of Δ
            if M:
                parts.append(fastcost.landmark_quadratic(
                    self.R.transpose(1, 0, 2).reshape(3, 3 * M),
                    np.einsum("ja,jai->ji", self.o, self.R).reshape(3 * M),
                    local_mean[:, scene], np.stack([sym[1 + j] for j in scene], axis=1)))
            if on_robot:                         # already in its own frame: A = W, K̂ = x̂, g = 0
                j = on_robot[0]                  # (the kernels take one: the torso)
                parts.append((sym[1 + j], local_mean[:, j], np.zeros((T, 3 * P)), np.zeros(T)))
            n = 3 * P * len(parts)
            A = np.zeros((T, n, n))
            for k, part in enumerate(parts):
                A[:, 3 * P * k:3 * P * (k + 1), 3 * P * k:3 * P * (k + 1)] = part[0]
            K_hat = np.concatenate([p[1] for p in parts], axis=1) if parts else np.zeros((T, 0))
            g = np.concatenate([p[2] for p in parts], axis=1) if parts else np.zeros((T, 0))
            c = sum(p[3] for p in parts) if parts else np.zeros(T)
            args = (np.ascontiguousarray(tool.points @ tool.mount.T), *robot.point_chain(),
                    robot.walk_steps(names[on_robot[0]]) - 1 if on_robot else -1,
                    np.ascontiguousarray(mean[:, self._blocks[0]]), sym[0],
                    *(np.ascontiguousarray(a, dtype=float) for a in (A, K_hat, g, c)))
            self._fast = args
        return args

    def _fast_sum(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """H(θ, t) (N,) for checked Q (N, 6) and t (N,) int; see :meth:`__call__`."""
        from dgmp.fast import cost as fastcost
        return fastcost.h_sum(np.ascontiguousarray(Q, dtype=float), t.astype(np.int64),
                              *self._kernel_args())

    def edge_sums(self, X1: np.ndarray, X2: np.ndarray, t1: np.ndarray, t2: np.ndarray,
                  add: float = 0.0, src: np.ndarray | None = None,
                  dst: np.ndarray | None = None, last: np.ndarray | None = None,
                  last_slots: np.ndarray | None = None) -> np.ndarray:
        """Σ_{t=t1+1..t2} (H(x1 + (x2 - x1)(t - t1)/(t2 - t1), t) + add) for many edges at once.

        The edge cost of the planners (Sec. 3.2.2, :func:`dgmp.problem.edge_cost`), one term
        ``H(x2, t1) + add`` when t2 == t1. The fast engine sums the paper's terms in a compiled
        loop without storing the interpolated configurations and adds the user terms at them;
        the reference engine evaluates :meth:`__call__` at them, in chunks of 65,536.

        Parameters
        ----------
        X1, X2 : ndarray, shape (E, 6)
            Edge sources and targets, radians; with ``src`` and ``dst``, any number of rows.
        t1, t2 : ndarray of int, shape (E,)
            Their slots, 0 <= t1 <= t2 < T.
        add : float
            Added to every term (the planners' cost floor).
        src, dst : ndarray of int, shape (E,), optional
            Edge e runs from X1[src[e]] to X2[dst[e]] (a roadmap's nodes, not gathered).
        last, last_slots : ndarray, shape (len(X2),), optional
            ``last[k]`` = H(X2[k], last_slots[k]) + add, given (a roadmap's node values): the
            last term of an edge into row k whose t2 is ``last_slots[k]`` is taken from it
            (the term at x2 itself rather than at x1 + 1.0 (x2 - x1), equal to rounding).

        Returns
        -------
        ndarray, shape (E,)
        """
        X1 = np.ascontiguousarray(X1, dtype=float)
        X2 = np.ascontiguousarray(X2, dtype=float)
        t1 = np.asarray(t1).astype(np.int64).reshape(-1)
        t2 = np.asarray(t2).astype(np.int64).reshape(-1)
        if (src is None) != (dst is None):
            raise ValueError("edge_sums: give both src and dst, or neither")
        if src is None:
            src = dst = np.arange(len(X1))
            same = X1.shape == X2.shape
        else:
            src = np.asarray(src).astype(np.int64, copy=False).reshape(-1)
            dst = np.asarray(dst).astype(np.int64, copy=False).reshape(-1)
            same = src.shape == dst.shape and X1.ndim == X2.ndim and X1.shape[1:] == X2.shape[1:]
        if not same or X1.ndim != 2 or X1.shape[1] != len(robot.JOINT_NAMES) \
                or t1.shape != t2.shape or len(t1) != len(src):
            raise ValueError(f"edge_sums: X1 {X1.shape}, X2 {X2.shape}, t1 {t1.shape}, "
                             f"t2 {t2.shape}, src {src.shape}, dst {dst.shape}: expected "
                             f"(E, 6), (E, 6), (E,), (E,) (or X1, X2 (N, 6) with src, dst (E,))")
        if t1.size and (t1.min() < 0 or t2.max() >= self.T or np.any(t2 < t1)):
            raise ValueError(f"edge_sums: slots must satisfy 0 <= t1 <= t2 < {self.T}")
        if src.size and (min(src.min(), dst.min()) < 0 or src.max() >= len(X1)
                         or dst.max() >= len(X2)):
            raise ValueError(f"edge_sums: src, dst must index the {len(X1)} and {len(X2)} rows")
        if (last is None) != (last_slots is None):
            raise ValueError("edge_sums: give both last and last_slots, or neither")
        if last is None:
            last, last_slots = np.zeros(0), np.zeros(0, dtype=np.int64)
        else:
            last = np.ascontiguousarray(last, dtype=float).reshape(-1)
            last_slots = np.asarray(last_slots).astype(np.int64, copy=False).reshape(-1)
            if len(last) != len(X2) or len(last_slots) != len(X2):
                raise ValueError(f"edge_sums: last {last.shape} and last_slots "
                                 f"{last_slots.shape}: expected ({len(X2)},), one per row of X2")
        if len(t1) == 0:
            return np.zeros(0)
        if self.engine == "fast":
            from dgmp.fast import cost as fastcost
            out = fastcost.edge_sums(X1, X2, src, dst, t1, t2, float(add), last, last_slots,
                                     *self._kernel_args())
            if not self.user_terms:
                return out
        given = last_slots[dst] == t2 if len(last) else np.zeros(len(t1), bool)   # last terms
        if self.engine == "fast":            # a given last term holds the user terms already
            return out + edge_term_sums(X1, X2, src, dst, t1, t2, given,
                                         lambda P, s: self._user_values(P, s).sum(axis=1))
        out = edge_term_sums(X1, X2, src, dst, t1, t2, given,       # H at every term, Sec. 3.2.2
                              lambda P, s: self(P, s) + float(add))
        out[given] += last[dst[given]]
        return out

    def linearize(self, Q: np.ndarray, t: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Residuals and their Jacobians per feature block, for Gauss-Newton steps.

        Parameters
        ----------
        Q : ndarray, shape (N, 6)
        t : ndarray of int, shape (N,) or scalar

        Returns
        -------
        list of (r, J)
            ``r`` (N, d_k) the residual of :meth:`residuals`, ``J`` (N, d_k, 6) its derivative
            with respect to θ: the identity for the joint block, ``R_jᵀ ∂K/∂θ`` for landmark j
            (metres per radian; for the torso the derivative of the torso-frame points), then
            per user term r = √f (N, 1) and J = ∇f / (2√f) (N, 1, 6) (class docstring).
            ``H = Σ_k rᵀ W_k r`` and ``∇H = 2 Σ_k Jᵀ W_k r`` with W_k :attr:`block_weights`.
        """
        Q, t = self._check(Q, t)
        res = self._residuals(Q, t)
        J = robot.tool_points_jacobian(Q, self.model.tool)                   # ∂K/∂θ, (N, 3P, 6) world
        n, P = len(Q), self._n_points
        eye = np.broadcast_to(np.eye(Q.shape[1]), (n, Q.shape[1], Q.shape[1]))
        out = [(res[0], eye)]
        Jp = J.reshape(n, P, 3, -1)
        in_scene = iter(range(len(self.R)))
        for name, r in zip(self.model.landmarks, res[1:]):
            if name in features.ROBOT_LANDMARKS:
                out.append((r, robot.tool_points_jacobian(Q, self.model.tool, frame=name)))
                continue
            Jl = np.einsum("ba,npbk->npak", self.R[next(in_scene)], Jp)       # R_jᵀ ∂K/∂θ
            out.append((r, Jl.reshape(n, 3 * P, -1)))
        return out + self._user_blocks(Q, t)

    def value_and_gradient(self, Q: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H(θ, t) and its gradient with respect to θ.

        Parameters
        ----------
        Q : ndarray, shape (N, 6)
        t : ndarray of int, shape (N,) or scalar

        Returns
        -------
        H : ndarray, shape (N,)
        grad : ndarray, shape (N, 6)
            ∂H/∂θ, per radian.
        """
        Q, t = self._check(Q, t)
        H = np.zeros(len(Q))
        grad = np.zeros_like(Q)
        for (r, J), W in zip(self.linearize(Q, t), self.block_weights):
            Wr = np.einsum("nij,nj->ni", W[t], r)
            H += np.einsum("ni,ni->n", r, Wr)
            grad += 2.0 * np.einsum("ni,nij->nj", Wr, J)                    # ∇(rᵀWr) = 2 Jᵀ W r
        return H, grad

    def mean_points_world(self) -> np.ndarray:
        """The learned mean tool points of each landmark, placed in this scene.

        Returns
        -------
        ndarray, shape (T, M, P, 3)
            ``R_j x̂_t^(j) + o_j`` (Sec. 3.1.2), metres: where each landmark's model wants the
            tool points at each slot; the torso placed at the mean configuration θ̂_t.
        """
        m = self.model
        local = np.stack([m.mean[:, b] for b in self._blocks[1:]], axis=1)
        local = local.reshape(m.T, len(m.landmarks), self._n_points, 3)
        out = np.empty_like(local)
        in_scene = [j for j, n in enumerate(m.landmarks) if n not in features.ROBOT_LANDMARKS]
        if in_scene:
            out[:, in_scene] = features.to_world(local[:, in_scene], self.R, self.o)
        for j, name in enumerate(m.landmarks):
            if name in features.ROBOT_LANDMARKS:
                F = robot.fk(m.joint_mean, m.tool).frame(name)                 # (T, 4, 4)
                out[:, j] = np.einsum("tab,tpb->tpa", F[:, :3, :3], local[:, j]) + F[:, None, :3, 3]
        return out


@dataclass(frozen=True)
class LinkHeightTerm:
    """A cost term of one's own (:meth:`CostMetric.with_term`): keep a link low.

    ``weight · max(z(θ) - height, 0)²``, z(θ) the height of the link's frame origin
    (:func:`dgmp.world.robot.fk`), metres; 0 at or below ``height``, whatever the slot.

    Attributes
    ----------
    link : str
        A link of :data:`dgmp.world.robot.LINK_NAMES`, e.g. ``"RElbow"``.
    height : float
        Height above the floor below which the term is 0, metres (e.g. the table top).
    weight : float
        Units of H per square metre.
    """

    link: str = "RElbow"
    height: float = 0.0
    weight: float = 1000.0

    def __post_init__(self):
        if self.link not in robot.LINK_NAMES:
            raise ValueError(f"link: expected one of {list(robot.LINK_NAMES)}, got {self.link!r}")
        if not (math.isfinite(self.height) and math.isfinite(self.weight) and self.weight >= 0):
            raise ValueError(f"height, weight: expected finite numbers, weight >= 0, got "
                             f"{self.height!r}, {self.weight!r}")

    def __call__(self, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The term for configurations Q (N, 6), radians, at slots t (N,): shape (N,)."""
        z = robot.fk(Q).frame(self.link)[:, 2, 3]
        return self.weight * np.maximum(z - self.height, 0.0) ** 2


def _check_demos(demos: Sequence, names: Sequence[str], tool: str) -> None:
    """Raise ValueError naming the demonstration and field that cannot be learned from.

    ``tool`` is the tool every demonstration must carry (demonstrations without a ``tool``
    attribute are accepted).
    """
    for i, d in enumerate(demos):
        label = getattr(d, "name", None) or f"demos[{i}]"
        q = np.asarray(d.q, float)
        if q.ndim != 2 or q.shape[1] != len(robot.JOINT_NAMES) or len(q) < 2:
            raise ValueError(f"{label}: field 'q' has shape {q.shape}, expected (T, 6) with T >= 2")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"{label}: field 'q' contains NaN or infinite values")
        t = np.asarray(d.t, float)
        if t.shape != (len(q),):
            raise ValueError(f"{label}: field 't' has shape {t.shape}, expected ({len(q)},)")
        if not np.all(np.diff(t) > 0):
            raise ValueError(f"{label}: field 't' is not strictly increasing")
        missing = [n for n in features.scene_landmarks(names) if n not in d.landmarks]
        if missing:
            raise ValueError(f"{label}: landmarks {missing} missing (has {sorted(d.landmarks)})")
        demo_tool = getattr(d, "tool", tool)
        if demo_tool != tool:
            raise ValueError(f"{label}: tool {demo_tool!r} differs from {tool!r}")


def default_landmarks(demos: Sequence) -> tuple[str, ...]:
    """The landmarks :func:`learn` uses when ``LearnOptions.landmarks`` is None: the robot's
    torso (:data:`dgmp.learning.features.ROBOT_LANDMARKS`), then the sensed landmarks of the first
    demonstration in the order of its sidecar, e.g. ``("torso", "chair", "bowl", "cup")``."""
    if not demos:
        raise ValueError("demos: no demonstrations")
    return features.ROBOT_LANDMARKS + features.scene_landmarks(demos[0].landmarks)


def learn(demos: Sequence, options: LearnOptions = LearnOptions(), tool: str | None = None,
          verbose: bool = False) -> TaskModel:
    """The DGMP learning phase: features, iterative weighted DTW, statistics (Sec. 3.1).

    Parameters
    ----------
    demos : sequence of Demonstration
        At least two demonstrations (``q`` (T_i, 6) radians, ``t`` (T_i,) seconds,
        ``landmarks``, ``tool``), any lengths.
    options : LearnOptions
    tool : str, optional
        Tool whose points are tracked; default the demonstrations' tool. The demonstrations
        must agree on their tool either way.
    verbose : bool
        Print one line per alignment round.

    Returns
    -------
    TaskModel
        With ``T`` = the length of the reference (medoid) demonstration.

    Raises
    ------
    ValueError
        Fewer than 2 demonstrations, a malformed demonstration, a landmark missing from one, or
        demonstrations with different tools (naming the demonstration).
    """
    start = time.perf_counter()
    demos = list(demos)
    if len(demos) < 2:
        raise ValueError(f"demos: need at least 2 demonstrations, got {len(demos)}")
    tool = tool or demos[0].tool
    if tool not in robot.TOOLS:
        raise ValueError(f"tool: expected one of {sorted(robot.TOOLS)}, got {tool!r}")
    names = tuple(options.landmarks) if options.landmarks is not None else default_landmarks(demos)
    if not names:
        raise ValueError("landmarks: no landmarks to learn from (options.landmarks is empty and "
                         "the first demonstration has none)")
    _check_demos(demos, names, getattr(demos[0], "tool", tool))
    # X^E_i = [X^θ, X^(1), ..., X^(M)] per demonstration, Sec. 3.1.1
    seqs = [features.motion_features(d.q, d.landmarks, names, tool) for d in demos]
    blocks = features.feature_blocks(len(robot.TOOLS[tool].points), len(names))
    floors = [options.joint_floor] + [options.point_floor] * len(names)
    # g_i by DTW, refined with inverse-covariance weights until it converges, Sec. 3.1.2
    result = align.align(seqs, blocks, max_rounds=options.max_rounds, ridge=options.ridge,
                         floors=floors, tol=options.tol, verbose=verbose)
    # W = (Σ̂ regularised)⁻¹ per block and slot, the weights of H, Sec. 3.1.2
    weight = [align.regularize(c, ridge=options.ridge, floor=f) for c, f in zip(result.covs, floors)]
    duration = float(np.mean([d.t[-1] - d.t[0] for d in demos]))
    T = result.mean.shape[0]
    model = TaskModel(tool=tool, landmarks=names, mean=result.mean, cov=list(result.covs),
                      weight=weight, dt=duration / max(T - 1, 1), rounds=result.rounds,
                      converged=result.converged, ridge=options.ridge, floors=tuple(floors),
                      aligned=result.aligned, taus=result.taus,
                      demo_names=tuple(str(getattr(d, "name", i)) for i, d in enumerate(demos)),
                      history=list(result.history))
    model.learn_seconds = time.perf_counter() - start
    return model


def phase_spans(model: TaskModel, demos: Sequence) -> dict[str, tuple[int, int]]:
    """The aligned slots at which each recorded phase of the demonstrations starts and ends.

    The synthetic demonstrator (:mod:`dgmp.learning.demos`) records the start and end time of each
    part of a demonstration (``Demonstration.phases``: ``"dip"``, ``"scoop"``, ``"carry"``,
    ``"pour"``, ...).  Demonstration i is at its own sample index s_i at such a time; the
    model's alignment reads it at the first slot t where ``model.taus[i, t]`` reaches s_i.  The
    median over the demonstrations is the phase's slot (aligned, they agree to a few slots).

    Parameters
    ----------
    model : TaskModel
        Learned from ``demos`` (``model.taus`` and ``model.demo_names``).
    demos : sequence of Demonstration
        The demonstrations, with phases.

    Returns
    -------
    dict of str to (int, int)
        Start and end slot of every phase that all matched demonstrations recorded; empty when
        the model has no alignment or the demonstrations no phases (real recordings).
    """
    if model.taus is None:
        return {}
    by_name = {getattr(d, "name", ""): d for d in demos}
    matched = [(i, by_name[n]) for i, n in enumerate(model.demo_names) if n in by_name]
    if not matched:
        return {}
    names = set.intersection(*(set(getattr(d, "phases", {})) for _, d in matched))

    def slot(i, d, time_s):
        index = float(np.interp(time_s, d.t, np.arange(len(d.t))))
        reached = np.flatnonzero(model.taus[i] >= index - 1e-9)
        return int(reached[0]) if reached.size else model.T - 1

    out = {}
    for name in sorted(names):
        ends = [[slot(i, d, d.phases[name][k]) for i, d in matched] for k in (0, 1)]
        out[name] = (int(np.median(ends[0])), int(np.median(ends[1])))
    return out


def phase_slots(model: TaskModel, demos: Sequence, phase: str) -> slice:
    """The aligned time slots at which every demonstration is in a named phase.

    The synthetic demonstrator notes when each part of a demonstration happens
    (``Demonstration.phases``, e.g. ``"carry"`` or ``"wipe"``, in seconds); the alignment says
    which sample of each demonstration is read at each slot (``model.taus``). A slot belongs to
    the phase when every demonstration's sample read there lies in that demonstration's span.

    Parameters
    ----------
    model : TaskModel
        Learned from ``demos`` (holds ``taus``).
    demos : sequence of Demonstration
        The demonstrations, in the order they were learned from.
    phase : str
        Name of the phase.

    Returns
    -------
    slice
        The longest run of such slots (:func:`dgmp.learning.features.longest_run`); ``slice(0, 0)``
        if there is none.

    Raises
    ------
    ValueError
        If the model has no ``taus``, the number of demonstrations differs, or a demonstration
        does not record the phase (naming it).
    """
    if model.taus is None:
        raise ValueError("model: has no alignment (model.taus is None)")
    demos = list(demos)
    if len(demos) != len(model.taus):
        raise ValueError(f"demos: {len(demos)} demonstrations, the model was learned from "
                         f"{len(model.taus)}")
    inside = np.ones(model.T, bool)
    for d, tau in zip(demos, model.taus):
        span = getattr(d, "phases", {}).get(phase)
        if span is None:
            raise ValueError(f"{getattr(d, 'name', 'demo')}: no phase {phase!r} recorded "
                             f"(has {sorted(getattr(d, 'phases', {}))})")
        t = np.interp(tau, np.arange(len(d.t)), d.t)          # time of the sample read at each slot
        inside &= (t >= span[0]) & (t <= span[1])
    return features.longest_run(inside)
