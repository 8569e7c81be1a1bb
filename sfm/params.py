"""Model parameters (SPEC 2.4), with every default in exactly one place.

The defaults are the values the IRI group's Extended Social Force Model (ESFM) code uses for the
collision-prediction model: person-person from Zanlungo, Ikeda & Kanda (2011), "Social force model with
explicit collision prediction", EPL 93; person-robot from Ferrer, Garrell & Sanfeliu (2013), "Robot companion:
a social-force based approach with human awareness-navigation in crowded environments", IROS; person-obstacle
from Helbing & Molnar (1995) as used in the same code.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Final, Literal

import numpy as np

PERSON: Final = 0
ROBOT: Final = 1
N_KINDS: Final = 2

AgentModel = Literal["zanlungo", "helbing"]
Delta = Literal["current", "predicted"]


@dataclass(frozen=True)
class Interaction:
    """Strength, range and contact distance of one repulsive interaction (paper eqs. 2-3).

    Attributes:
        A: strength in m/s² (unit mass, so a force is an acceleration).
        B: range in m; must be positive.
        d: contact distance in m (``d_z`` in eq. 2, ``d_q`` in SPEC 2.3).
    """

    A: float
    B: float
    d: float

    def __post_init__(self) -> None:
        for name in ("A", "B", "d"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"Interaction.{name} must be finite, got {getattr(self, name)!r}")
        if self.B <= 0:
            raise ValueError(f"Interaction.B must be > 0, got {self.B!r}")


@dataclass(frozen=True)
class Params:
    """Every parameter of the engine. Frozen: derive variants with ``dataclasses.replace``.

    Interactions are looked up by the pair (kind of the agent that feels the force, kind of the agent that
    exerts it); ``PERSON = 0``, ``ROBOT = 1``.
    """

    # Inverse relaxation times k = 1/tau of the goal force (eq. 1), by kind of the agent, 1/s.
    k_person: float = 1.52  # Zanlungo et al. 2011 (SPEC 2.4, person <- person row)
    k_robot: float = 2.3  # Ferrer et al. 2013, IRI ESFM (SPEC 2.4, person <- robot row)
    desired_speed: float = 1.3  # m/s, SPEC 2.4

    person_from_person: Interaction = Interaction(A=1.13, B=0.71, d=0.0)  # Zanlungo et al. 2011
    person_from_robot: Interaction = Interaction(A=2.66, B=0.79, d=0.4)  # Ferrer et al. 2013
    # SPEC 2.4 gives no robot rows; a robot steered by the engine treats people as people treat it, and
    # other robots as people treat people. Override when the robot has its own planner.
    robot_from_person: Interaction = Interaction(A=2.66, B=0.79, d=0.4)
    robot_from_robot: Interaction = Interaction(A=1.13, B=0.71, d=0.0)
    obstacle: Interaction = Interaction(A=10.0, B=0.1, d=0.2)  # Helbing & Molnar 1995, IRI ESFM

    agent_model: AgentModel = "zanlungo"  # SPEC 2.3; "helbing" is the isotropic alternative (eq. 2)
    delta: Delta = "current"  # SPEC 2.3: "current" = paper eq. 3, "predicted" = Zanlungo et al. 2011
    t_min: float = 0.1  # s, SPEC 2.3: keeps |v_p| / t_p bounded
    cone_angle: float = math.pi / 4  # rad, SPEC 2.3: q must approach inside this cone
    agent_cutoff: float = 6.0  # m, SPEC 2.3; agents at distance < cutoff interact
    # m: a shorter (or longer) cut-off where the neighbour q is a person (the person <- person and robot <- person
    # rows); None: agent_cutoff for every pair. The scene rollout's people feel people within 2 m (chosen on
    # validation) and robots within agent_cutoff.
    person_cutoff: float | None = None
    obstacle_cutoff: float = 3.0  # m, SPEC 2.2: exp((0.2 - 3) / 0.1) ~ 7e-13
    heading_min_speed: float = 0.05  # m/s, SPEC 2.6: slower agents take the given heading or +x

    dt: float = 0.05  # s, SPEC 2.5 default simulator step
    max_speed_factor: float = 1.3  # SPEC 2.5: max speed = 1.3 x desired speed

    # The crowd-simulation preset (SPEC 2.7, `Params.crowd`): bodies, contact, walls, side preference,
    # arrival and headway. All off here: `compute_forces` never reads them, and `step` with these defaults is SPEC 2.5.
    body_radius: float = 0.2  # m, the default radius of `State.create` (read only when contact is on)
    body_stiffness: float = 0.0  # s⁻², k of the body force k g n per unit mass; 0: no contact
    body_friction: float = 0.0  # 1/(m s), κ of the sliding friction κ g Δv_t t per unit mass
    contact_dt: float = 0.01  # s, the longest contact sub-step (see sfm._contact)
    walls_hold: bool = False  # no step moves a centre across an obstacle boundary
    # Bodies that do not squeeze (sfm._contact, "Hard bodies"): in each contact sub-step, of every pair of listed
    # bodies whose velocities would close more than their free gap, each removes half the excess (three passes,
    # each agent then kept to its top speed); the spring still pushes overlaps apart. Read only with bodies.
    hard_bodies: bool = False
    side_preference: float = 0.0  # rad: agent forces turned counter-clockwise by this (evade to the right)
    arrival_radius: float = 0.0  # m: within this of its goal an agent's desired speed falls linearly to 0
    # Speed-headway rule: desired speed at most (s - headway_gap) / headway_time, s the distance to the nearest
    # agent in the lane ahead (Seyfried et al. 2005's form). headway_time 0: off.
    headway_time: float = 0.0  # s
    headway_gap: float = 0.36  # m (Seyfried et al. 2005's single-file value; the crowd preset takes 0.3)
    # Field of view (step only; compute_forces keeps the paper's sum): heading = the direction to the goal. The
    # neighbours ahead share the first approach among those ahead (SPEC 2.3's t_p over them alone); of the
    # force of a neighbour behind, the part pushing along the heading weighs rear_push. 1: off.
    rear_push: float = 1.0
    # Yielding (read with the headway rule only): desired speed at most g / yield_time, g the free gap between
    # this body and the nearest one within yield_cone of its walking direction (one not walking at it): people
    # who touch the one ahead stop pressing. yield_time 0: off.
    yield_time: float = 0.0  # s
    yield_cone: float = math.pi / 4  # rad, half the angle of the cone ahead
    # Social groups (Moussaïd et al. 2010, `sfm.groups`), felt only by members of a group (`State.groups`):
    # gaze, attraction and repulsion within the group. All zero here; the crowd preset takes the paper's fit.
    group_gaze: float = 0.0  # 1/s, β1: braking -β1 α v, α how far the head turns beyond the vision field
    group_attraction: float = 0.0  # m/s², β2: toward the group's centre when farther than (n - 1) / 2 m
    group_repulsion: float = 0.0  # m/s², β3: away from each member closer than group_repulsion_distance
    group_repulsion_distance: float = 0.8  # m, d0
    group_vision: float = math.pi / 2  # rad, φ: half the vision field (a head turn within it costs nothing)

    # Numerical guard, not a model parameter: exponents of the repulsions are clipped here so that an
    # agent deep inside an obstacle gets a huge but finite force (exp(300) ~ 2e130). With B = 0.1 m the
    # formula is exact up to 30 m of penetration.
    max_exponent: float = 300.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float | int) and not isinstance(value, bool):
                if not math.isfinite(value):
                    raise ValueError(f"Params.{f.name} must be finite, got {value!r}")
        positive = ("t_min", "agent_cutoff", "obstacle_cutoff", "dt", "max_exponent", "contact_dt")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"Params.{name} must be > 0, got {getattr(self, name)!r}")
        if self.person_cutoff is not None and not (isinstance(self.person_cutoff, float | int)
                                                   and not isinstance(self.person_cutoff, bool)
                                                   and math.isfinite(self.person_cutoff) and self.person_cutoff > 0):
            raise ValueError(f"Params.person_cutoff must be None or a finite number > 0, got {self.person_cutoff!r}")
        for name in ("k_person", "k_robot", "desired_speed", "heading_min_speed", "max_speed_factor", "body_radius",
                     "body_stiffness", "body_friction", "arrival_radius", "headway_time", "headway_gap",
                     "yield_time",
                     "group_gaze", "group_attraction", "group_repulsion", "group_repulsion_distance"):
            if getattr(self, name) < 0:
                raise ValueError(f"Params.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0 < self.cone_angle <= math.pi:
            raise ValueError(f"Params.cone_angle must be in (0, pi], got {self.cone_angle!r}")
        if self.agent_model not in ("zanlungo", "helbing"):
            raise ValueError(f"Params.agent_model must be 'zanlungo' or 'helbing', got {self.agent_model!r}")
        if self.delta not in ("current", "predicted"):
            raise ValueError(f"Params.delta must be 'current' or 'predicted', got {self.delta!r}")

        for name in ("walls_hold", "hard_bodies"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Params.{name} must be a bool, got {getattr(self, name)!r}")
        if not 0.0 <= self.rear_push <= 1.0:
            raise ValueError(f"Params.rear_push must be in [0, 1], got {self.rear_push!r}")
        if not 0.0 < self.yield_cone < math.pi / 2:
            raise ValueError(f"Params.yield_cone must be in (0, pi/2) rad, got {self.yield_cone!r}")
        if not 0.0 <= self.group_vision <= math.pi:
            raise ValueError(f"Params.group_vision must be in [0, pi] rad, got {self.group_vision!r}")
        if not -math.pi / 2 <= self.side_preference <= math.pi / 2:
            raise ValueError(f"Params.side_preference must be in [-pi/2, pi/2] rad, got {self.side_preference!r}")

    @classmethod
    def crowd(cls, **overrides) -> "Params":
        """The crowd-simulation preset (SPEC 2.7): the paper's forces plus what a simulator needs.

        * Bodies of radius 0.2 m (``body_radius``; `State.create` gives every agent this unless told
          otherwise), about a shoulder half-width (Weidmann 1993: 0.46 m shoulder width; Helbing, Farkas &
          Vicsek 2000 take radii of 0.25-0.35 m).
        * Contact: body force ``k g n`` and sliding friction ``κ g Δv_t t`` when bodies touch (overlap g),
          against other agents and walls: k = 1.2e5 kg/s² and κ = 2.4e5 kg/(m s) of Helbing, Farkas & Vicsek
          2000 for 80 kg, i.e. 1500 s⁻² and 3000 1/(m s) per unit mass. Integrated in sub-steps of at most
          ``contact_dt`` = 0.01 s (`sfm._contact`: stable at dt = 0.05 and 0.1 s).
        * Bodies that do not squeeze (``hard_bodies``): within each sub-step, no pair of bodies closes more than
          its free gap (each removes half the excess; `sfm._contact`), so two 0.2 m bodies stay 0.4 m
          apart where nobody is crushed; the spring alone let them press 2-4 cm into each other.
        * Walls that hold (``walls_hold``): no sub-step moves a centre across an obstacle boundary.
        * Side preference: agent forces turned 10° counter-clockwise, so that an exactly aligned encounter
          (a walker behind a slower one, two people head on) resolves to the walker's right instead of a
          stand-off: the asymmetric interaction of Helbing & Molnár 1995 ("pedestrians prefer to walk on the
          right-hand side"). Deterministic.
        * Arrival: within 0.5 m of its goal an agent's desired speed falls linearly to zero (Reynolds 1999's
          "arrival" steering), so that agents stop on their goals instead of circling them.
        * Speed and headway: desired speed at most (s − 0.3 m) / 0.3 s, s the distance to the nearest agent
          in the lane ahead (the form of Seyfried et al. 2005, d = a + T v; T and a fitted to Weidmann's
          fundamental diagram, docs/verification.md). Two agents facing each other do not wait for each other.
        * Yielding: desired speed at most g / 0.2 s, g the free gap to the nearest body within 0.8 rad (46°)
          of the walking direction that does not walk at this one: people who touch the one ahead stop
          pressing into it (``yield_time``, ``yield_cone``).
        * Field of view (``rear_push`` = 0.6): with the direction to the goal as the heading, the neighbours
          ahead share the first approach among those ahead (SPEC 2.3's t_p over what one sees), and of a
          neighbour behind only 60 % of the push along the heading acts: the crowd behind a door does not
          drive the people at its front through it (Helbing & Molnár 1995 weigh what is outside the field of
          view by c = 0.5). `compute_forces` keeps SPEC 2.3's sum: the SoFGAN features are unchanged.
        * Top speed = the desired speed (``max_speed_factor`` 1.0, SPEC 2.5's default is 1.3): nobody is
          pushed past it. 0.6, 1.0 and the yielding are chosen on the fundamental diagram and the 1 m
          door of four rooms together (docs/verification.md, "Door flow"; with hard bodies tried again: 2026-12-25).
        * Groups (Moussaïd et al. 2010), for the agents a state puts in groups (`State.groups`; nobody else
          feels them): a member whose head must turn beyond the vision field (±90°) to see the rest of its
          group brakes, ``−β1 α v``; one farther than ``(n − 1) / 2`` m from its group's centre is drawn to
          it with ``β2``; members closer than 0.8 m push apart with ``β3`` each. β1 = 4 s⁻¹, β2 = 3 and
          β3 = 1 m/s², d0 = 0.8 m: the paper's calibration (`sfm.groups`).

        Build obstacles with ``Obstacles.from_geometries(..., merge=True)`` for a simulation, so that a wall
        built of pieces pushes as one. Keyword arguments override any field.
        """
        preset = dict(body_radius=0.2, body_stiffness=1500.0, body_friction=3000.0, contact_dt=0.01,
                      walls_hold=True, hard_bodies=True, side_preference=math.radians(10.0), arrival_radius=0.5,
                      headway_time=0.3, headway_gap=0.3, rear_push=0.6, max_speed_factor=1.0, yield_time=0.2,
                      yield_cone=0.8,
                      group_gaze=4.0, group_attraction=3.0, group_repulsion=1.0,
                      group_repulsion_distance=0.8, group_vision=math.pi / 2)
        preset.update(overrides)
        return cls(**preset)

    @property
    def groups(self) -> bool:
        """Whether `step` adds the group forces (for the agents of a group)."""
        return self.group_gaze > 0.0 or self.group_attraction > 0.0 or self.group_repulsion > 0.0

    @property
    def bodies(self) -> bool:
        """Whether bodies touch (stiffness or friction set): `step` then lists the pairs that can."""
        return self.body_stiffness > 0.0 or self.body_friction > 0.0

    @property
    def contact(self) -> bool:
        """Whether `step` integrates bodies (`bodies`) or walls that hold."""
        return self.bodies or self.walls_hold

    @property
    def cutoffs(self) -> tuple[float, float]:
        """``(with a person, with a robot)``: m, the agent cut-off by the kind of the neighbour q."""
        person = self.agent_cutoff if self.person_cutoff is None else float(self.person_cutoff)
        return person, self.agent_cutoff

    @property
    def interaction_reach(self) -> float:
        """m, the farthest two agents interact (the larger of `cutoffs`)."""
        return max(self.cutoffs)

    def pair_table(self) -> np.ndarray:
        """Interaction parameters by pair, shape ``[N_KINDS, N_KINDS, 3]`` = (A, B, d)[kind_p, kind_q]."""
        return self._memo("pair_table", _pair_table)

    def k_by_kind(self) -> np.ndarray:
        """Inverse relaxation time by kind, shape ``[N_KINDS]``, 1/s."""
        return self._memo("k_by_kind", _k_by_kind)

    def _memo(self, name: str, build) -> np.ndarray:
        # Kept on the instance too (outside the fields: equality and hashing ignore it): the shared cache
        # hashes all the fields on every call, ~1 µs, and each step asks twice.
        key = "_memo_" + name
        value = self.__dict__.get(key)
        if value is None:
            value = self.__dict__[key] = build(self)
        return value


# Built once per Params value (Params is frozen and hashable); the arrays are read-only.
@functools.lru_cache(maxsize=256)
def _pair_table(self: Params) -> np.ndarray:
    table = np.empty((N_KINDS, N_KINDS, 3))
    rows = {
        (PERSON, PERSON): self.person_from_person,
        (PERSON, ROBOT): self.person_from_robot,
        (ROBOT, PERSON): self.robot_from_person,
        (ROBOT, ROBOT): self.robot_from_robot,
    }
    for (p, q), inter in rows.items():
        table[p, q] = (inter.A, inter.B, inter.d)
    table.flags.writeable = False
    return table


@functools.lru_cache(maxsize=256)
def _k_by_kind(self: Params) -> np.ndarray:
    out = np.array([self.k_person, self.k_robot])
    out.flags.writeable = False
    return out


DEFAULT_PARAMS: Final = Params()
