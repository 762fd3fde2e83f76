r"""The general model of a planar tree-shaped walker.

A walker is a floating base (the hip, coordinates $x, y$ in the slope frame) with a
tree of rigid bodies hanging from it by revolute joints. The generalised coordinates
are

$$q = (x_\mathrm{hip}, y_\mathrm{hip}, \varphi_1, \dots, \varphi_{n_b}),$$

one *absolute* angle per body. **Angle convention:** $\varphi$ is measured from the
downward normal of the slope, counter-clockwise positive (x runs downhill, y is the
slope normal). A leg whose foot is ahead of the hip (larger x) has $\varphi > 0$; a
stance leg that the hip vaults over rotates with $\dot\varphi < 0$, as in the grids of
the study.

Each body has a local frame that coincides with the world axes at $\varphi = 0$: a
point with local coordinates $p$ sits at $o + R(\varphi) p$, where $o$ is the body's
joint (for a root body, the hip). A leg of length $l$ hanging from the hip has its end
at local $(0, -l)$.

The static [`Structure`][] (which bodies, joints, contacts, guards, which strategies)
is kept apart from the traced arrays of [`Model`][] (masses, lengths, stiffnesses,
slope, ...), so that `jax.vmap` over model parameters runs one compiled program.
Walkers are made with [`ModelBuilder`][] inside a pure function of their parameters.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._contact import ContactLaw, Ground

HIP = -1  # body index of the floating base


@dataclasses.dataclass(frozen=True)
class Structure:
    r"""Static description of a walker (hashable, never traced).

    **Fields:**

    - `name`: walker name.
    - `body_names`: one name per body, in the order of their angles in `q`.
    - `parents`: parent body of each body (`HIP` = -1 for bodies on the hip joint);
      parents come before children.
    - `lumped_bodies`: body carrying each lumped mass (`HIP` for the hip).
    - `contact_bodies`: body of each contact (point or arc).
    - `contact_feet`: foot index of each contact (contacts are switched per foot).
    - `foot_names`: one name per foot (foot 0 is the left foot, 1 the right).
    - `torsion_pairs`: (a, b) body pairs of the torsional spring-dampers; the element
      acts on the relative angle $\varphi_a - \varphi_b$.
    - `actuator_pairs`: (a, b) body pairs of the actuator torques.
    - `actuator_laws`: torque law of each actuator (see [`ACTUATOR_LAWS`][]).
    - `actuator_powered`: whether an actuator is a power source of the walker (its
      work counts in the cost of transport) or a passive device (a knee lock).
    - `actuator_lines`: per actuator, None (its law reads the relative angle of
      its pair) or `(tip_a, tip_b)`: its law reads the angle between two lines,
      from the joint of a to the joint of `tip_a` and from the joint of b to the
      joint of `tip_b` (a leg line, hip to ankle, for a two-segment leg).
    - `stop_pairs`: (a, b) body pairs of the joint stops (b hangs from a).
    - `guard_bodies`: body of each guard point (parts that must stay off the ground);
      `guard_names`: their names (a fall's reason names the guard that touched).
    - `strategies`: the event strategies, applied in order after every step.
    - `contact_names`, `torsion_names`, `actuator_names`: names of the contacts and
      force elements (in energy breakdowns and pictures).
    """

    name: str
    body_names: tuple[str, ...]
    parents: tuple[int, ...]
    lumped_bodies: tuple[int, ...]
    contact_bodies: tuple[int, ...]
    contact_feet: tuple[int, ...]
    foot_names: tuple[str, ...]
    torsion_pairs: tuple[tuple[int, int], ...]
    actuator_pairs: tuple[tuple[int, int], ...]
    guard_bodies: tuple[int, ...]
    strategies: tuple = ()
    contact_names: tuple[str, ...] = ()
    torsion_names: tuple[str, ...] = ()
    actuator_names: tuple[str, ...] = ()
    actuator_laws: tuple[str, ...] = ()
    actuator_powered: tuple[bool, ...] = ()
    actuator_lines: tuple = ()
    stop_pairs: tuple[tuple[int, int], ...] = ()
    stop_names: tuple[str, ...] = ()
    guard_names: tuple[str, ...] = ()

    @property
    def n_bodies(self) -> int:
        return len(self.body_names)

    @property
    def n_q(self) -> int:
        return 2 + self.n_bodies

    @property
    def n_feet(self) -> int:
        return len(self.foot_names)

    @property
    def n_contacts(self) -> int:
        return len(self.contact_bodies)

    @property
    def n_stops(self) -> int:
        return len(self.stop_pairs)


ACTUATOR_LAWS = {
    "constant": "tau = T",
    "exp_lock": "tau = -T exp(-r (theta - theta0)): opens the joint towards theta <= "
                "theta0, strongest there and fading exponentially as theta grows",
    "push_spring": "tau = max(-r (theta - theta0), 0): a one-sided spring pushing a "
                   "towards theta0 from below",
}
"""Torque laws of actuators by name, on the relative angle theta = phi_a - phi_b of
the pair (T = torque, r = rate, theta0 of the actuator), times the actuator's
gate."""


class Model(eqx.Module):
    """A walker: static structure plus traced parameters.

    **Fields** (shapes after the name; `nb` bodies, `nl` lumped masses, `nc` contacts,
    `nt` torsional elements, `na` actuators, `ng` guard points):

    - `structure`: the static [`Structure`][].
    - `mass (nb,)`, `com (nb, 2)`, `inertia (nb,)`: body mass, centre of mass in the
      body frame, inertia about the centre of mass.
    - `attach (nb, 2)`: the joint of each body in its parent's frame (hip: offset
      from the hip point, normally 0).
    - `lumped_mass (nl,)`, `lumped_pos (nl, 2)`: point masses on bodies.
    - `contact_pos (nc, 2)`, `contact_radius (nc,)`: contact point, or centre of a
      contact arc, in its body's frame, and the arc radius (0 = point contact).
    - `torsion_k`, `torsion_c`, `torsion_theta0 (nt,)`: spring stiffness (N m/rad),
      damping (N m s/rad) and rest angle of each torsional element.
    - `actuator_torque`, `actuator_rate`, `actuator_theta0 (na,)`: parameters T, r
      and theta0 of each actuator's law ([`ACTUATOR_LAWS`][]).
    - `actuator_line_weight (na,)`: for an actuator with lines, the weight of the
      lines' angle against its pair's in the angle its law reads (1: the lines').
    - `actuator_release (na,)`: release time (s) over which a lowered gate falls
      to its new value (0: at once; see [`Gates`][jaxwalk.Gates]).
    - `actuator_quiet_rate (na,)`: the pair's relative rate (rad/s) below which
      a strategy that waits for a quiet joint lowers the gate (the knee lock's
      `"quiet"` release; inf: it never waits).
    - `stop_pos (ns, 2)`, `stop_normal (ns, 2)`, `stop_k`, `stop_c (ns,)`: joint
      stops: a point of body b (its frame) that must stay behind the plane through
      b's joint with unit normal `stop_normal` (body a's frame); Hunt-Crossley law
      with stiffness `stop_k` and damping `stop_c` on the depth past the plane.
    - `guard_pos (ng, 2)`: guard points in their body frames.
    - `law`: [`ContactLaw`][]; `ground`: [`Ground`][].
    - `ref_length`: leg length (m), the scale of fall detection.
    """

    structure: Structure = eqx.field(static=True)
    mass: Float[Array, " nb"]
    com: Float[Array, "nb 2"]
    inertia: Float[Array, " nb"]
    attach: Float[Array, "nb 2"]
    lumped_mass: Float[Array, " nl"]
    lumped_pos: Float[Array, "nl 2"]
    contact_pos: Float[Array, "nc 2"]
    contact_radius: Float[Array, " nc"]
    torsion_k: Float[Array, " nt"]
    torsion_c: Float[Array, " nt"]
    torsion_theta0: Float[Array, " nt"]
    actuator_torque: Float[Array, " na"]
    actuator_rate: Float[Array, " na"]
    actuator_theta0: Float[Array, " na"]
    actuator_line_weight: Float[Array, " na"]
    actuator_release: Float[Array, " na"]
    actuator_quiet_rate: Float[Array, " na"]
    stop_pos: Float[Array, "ns 2"]
    stop_normal: Float[Array, "ns 2"]
    stop_k: Float[Array, " ns"]
    stop_c: Float[Array, " ns"]
    guard_pos: Float[Array, "ng 2"]
    law: ContactLaw
    ground: Ground
    ref_length: Float[Array, ""]

    @property
    def total_mass(self):
        return jnp.sum(self.mass) + jnp.sum(self.lumped_mass)


def _f(x):
    return jnp.asarray(x, dtype=float)


def _stack(rows, shape):
    if not rows:
        return jnp.zeros((0,) + shape)
    return jnp.stack([jnp.broadcast_to(_f(r), shape) for r in rows])


class ModelBuilder:
    """Builds a [`Model`][] from bodies, joints, masses, contacts and force elements.

    Values may be traced JAX arrays: call the builder inside a pure function of the
    walker's parameters and `jax.vmap` that function.

    ```python
    b = ModelBuilder("compass")
    left = b.body("left_leg", parent=HIP, mass=m, com=(0, -bb), inertia=m * rg**2)
    b.lumped(HIP, mass=M)
    b.contact(left, pos=(0, -(l - rho)), radius=rho, foot="left")
    ...
    model = b.build(law=law, ground=ground, ref_length=l)
    ```
    """

    def __init__(self, name: str):
        self.name = name
        self._bodies: list[tuple] = []
        self._lumped: list[tuple] = []
        self._contacts: list[tuple] = []
        self._feet: list[str] = []
        self._torsion: list[tuple] = []
        self._actuators: list[tuple] = []
        self._guards: list[tuple] = []
        self._stops: list[tuple] = []

    def _check_body(self, body: int, what: str):
        if not (body == HIP or 0 <= body < len(self._bodies)):
            raise ValueError(f"{what}: unknown body index {body}")

    def body(self, name, *, parent=HIP, mass, com, inertia, attach=(0.0, 0.0)) -> int:
        """Add a rigid body on a revolute joint at `attach` (parent frame); returns its
        index."""
        self._check_body(parent, f"body {name!r}")
        self._bodies.append((name, parent, mass, com, inertia, attach))
        return len(self._bodies) - 1

    def lumped(self, body, *, mass, pos=(0.0, 0.0)):
        """Add a point mass at `pos` in the frame of `body` (`HIP` for the hip)."""
        self._check_body(body, "lumped mass")
        self._lumped.append((body, mass, pos))

    def contact(self, body, *, pos, radius=0.0, foot: str, name: str | None = None):
        """Add a contact point (radius 0) or arc centred at `pos` on `body`, part of
        the foot named `foot` (contacts are switched on and off per foot)."""
        self._check_body(body, "contact")
        if foot not in self._feet:
            self._feet.append(foot)
        name = name or f"{foot} contact {sum(c[3] == self._feet.index(foot) for c in self._contacts)}"
        self._contacts.append((body, pos, radius, self._feet.index(foot), name))

    def torsion(self, a, b, *, k=0.0, c=0.0, theta0=0.0, name: str | None = None):
        r"""Add a torsional spring-damper on the relative angle
        $\theta = \varphi_a - \varphi_b$: it applies $\tau = -k(\theta - \theta_0) -
        c\dot\theta$ to `a` and $-\tau$ to `b`."""
        self._check_body(a, "torsion")
        self._check_body(b, "torsion")
        self._torsion.append(((a, b), k, c, theta0, name or f"torsion {len(self._torsion)}"))

    def actuator(self, a, b, *, torque=0.0, rate=0.0, theta0=0.0, law="constant",
                 powered=True, lines: tuple[int, int] | None = None,
                 line_weight=1.0, release_time=0.0, quiet_rate=jnp.inf,
                 name: str | None = None) -> int:
        """Add an actuator applying `gate * tau` to `a` and the reaction to `b`, tau
        from its `law` ([`ACTUATOR_LAWS`][]); the gate (in [-1, 1]) is set by a
        strategy. `powered=False` marks a passive device. `lines = (tip_a, tip_b)`:
        the law reads the angle between the line from a's joint to tip_a's joint
        and the line from b's joint to tip_b's joint instead of the pair's relative
        angle (see [`Structure`][]); `line_weight` w (traced, default 1) reads
        `theta_lines + (1 - w) (theta_pair - theta_lines)`, so w = 0 reads the pair's
        angle and a continuation in w is a homotopy between the two readings.
        `release_time` (s, traced, default 0): when a strategy lowers the gate,
        the torque falls to its new value along a smooth ramp over this time
        instead of at once (a knee lock released without throwing the energy its
        stop holds into the swing). `quiet_rate` (rad/s, traced, default inf): a
        strategy that releases the gate once its joint is quiet (the knee lock's
        `"quiet"` release) waits until the pair's relative rate is below this
        (inf: no wait). Returns its index."""
        self._check_body(a, "actuator")
        self._check_body(b, "actuator")
        if lines is not None:
            for tip in lines:
                self._check_body(tip, "actuator line")
                if tip == HIP:
                    raise ValueError("actuator line: a line ends at a body's joint, "
                                     "not at the hip")
        if law not in ACTUATOR_LAWS:
            raise ValueError(f"actuator law {law!r}: unknown; allowed: "
                             f"{', '.join(ACTUATOR_LAWS)}")
        self._actuators.append(((a, b), torque, name or f"actuator {len(self._actuators)}",
                                rate, theta0, law, bool(powered),
                                None if lines is None else tuple(lines), line_weight,
                                release_time, quiet_rate))
        return len(self._actuators) - 1

    def stop(self, a, b, *, pos, normal=(1.0, 0.0), k, c=0.0, name: str | None = None):
        """Add a joint stop between body `b` and its parent `a`: the point `pos` of
        `b` (b's frame) meets the plane through b's joint with unit normal `normal`
        (a's frame) and is pushed back by a Hunt-Crossley force (stiffness `k`,
        damping `c`) once past it. The force pair acts at coincident points, so it
        is a pure torque on the joint."""
        self._check_body(a, "stop")
        self._check_body(b, "stop")
        if b == HIP or self._bodies[b][1] != a:
            raise ValueError(f"stop: body {b} must hang from body {a}")
        self._stops.append(((a, b), pos, normal, k, c, name or f"stop {len(self._stops)}"))

    def guard(self, body, *, pos=(0.0, 0.0), name: str | None = None):
        """Add a guard point `pos` of `body` (its frame): the walker has fallen if it
        goes below the ground. `name` (default: the body's, or "hip") names it in
        a fall's reason."""
        self._check_body(body, "guard")
        if name is None:
            name = "hip" if body == HIP else self._bodies[body][0]
        self._guards.append((body, pos, name))

    def build(self, *, law: ContactLaw, ground: Ground, ref_length, strategies=()):
        if not self._bodies:
            raise ValueError("a walker needs at least one body")
        if len(self._feet) < 1:
            raise ValueError("a walker needs at least one foot contact")
        structure = Structure(
            name=self.name,
            body_names=tuple(b[0] for b in self._bodies),
            parents=tuple(b[1] for b in self._bodies),
            lumped_bodies=tuple(x[0] for x in self._lumped),
            contact_bodies=tuple(c[0] for c in self._contacts),
            contact_feet=tuple(c[3] for c in self._contacts),
            foot_names=tuple(self._feet),
            torsion_pairs=tuple(t[0] for t in self._torsion),
            actuator_pairs=tuple(a[0] for a in self._actuators),
            guard_bodies=tuple(g[0] for g in self._guards),
            guard_names=tuple(g[2] for g in self._guards),
            strategies=tuple(strategies),
            contact_names=tuple(c[4] for c in self._contacts),
            torsion_names=tuple(t[4] for t in self._torsion),
            actuator_names=tuple(a[2] for a in self._actuators),
            actuator_laws=tuple(a[5] for a in self._actuators),
            actuator_powered=tuple(a[6] for a in self._actuators),
            actuator_lines=tuple(a[7] for a in self._actuators),
            stop_pairs=tuple(x[0] for x in self._stops),
            stop_names=tuple(x[5] for x in self._stops),
        )
        return Model(
            structure=structure,
            mass=_stack([b[2] for b in self._bodies], ()),
            com=_stack([b[3] for b in self._bodies], (2,)),
            inertia=_stack([b[4] for b in self._bodies], ()),
            attach=_stack([b[5] for b in self._bodies], (2,)),
            lumped_mass=_stack([x[1] for x in self._lumped], ()),
            lumped_pos=_stack([x[2] for x in self._lumped], (2,)),
            contact_pos=_stack([c[1] for c in self._contacts], (2,)),
            contact_radius=_stack([c[2] for c in self._contacts], ()),
            torsion_k=_stack([t[1] for t in self._torsion], ()),
            torsion_c=_stack([t[2] for t in self._torsion], ()),
            torsion_theta0=_stack([t[3] for t in self._torsion], ()),
            actuator_torque=_stack([a[1] for a in self._actuators], ()),
            actuator_rate=_stack([a[3] for a in self._actuators], ()),
            actuator_theta0=_stack([a[4] for a in self._actuators], ()),
            actuator_line_weight=_stack([a[8] for a in self._actuators], ()),
            actuator_release=_stack([a[9] for a in self._actuators], ()),
            actuator_quiet_rate=_stack([a[10] for a in self._actuators], ()),
            stop_pos=_stack([x[1] for x in self._stops], (2,)),
            stop_normal=_stack([x[2] for x in self._stops], (2,)),
            stop_k=_stack([x[3] for x in self._stops], ()),
            stop_c=_stack([x[4] for x in self._stops], ()),
            guard_pos=_stack([g[1] for g in self._guards], (2,)),
            law=law,
            ground=ground,
            ref_length=_f(ref_length),
        )
