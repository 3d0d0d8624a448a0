"""Task-aware handover orientation constraints, each on a hand-made case (no simulation needed)."""

from __future__ import annotations

import numpy as np
import pytest

from llm_handover.core.transforms import angle_between_deg, transform_from
from llm_handover.core.types import Grasp
from llm_handover.errors import ConfigError, InputError
from llm_handover.handover.constraints import (
    HandoverContext,
    HumanPartFacing,
    SharpAway,
    Upright,
    constrained_handover_pose,
    make_constraints,
    upright_axis_world,
)

LOC = np.array([0.05, 0.0, 0.40])
HAND = np.array([0.60, 0.0, 0.40])  # the human is along +x


def _top_down(center) -> np.ndarray:
    z = np.array([0.0, 0.0, -1.0])
    y = np.array([0.0, 1.0, 0.0])
    return transform_from(np.column_stack([np.cross(y, z), y, z]), center)


def _apply(plan, ctx, v_world_pick):
    """Where a pick-time world vector points at the handover."""
    D = np.asarray(plan.gripper2world)[:3, :3] @ ctx.grasp2world[:3, :3].T
    return D @ v_world_pick


def _mug_lying():
    """A mug lying on its side: opening along -y, handle along +x... grasped top-down on the body."""
    grasp = Grasp(_top_down([0.0, 0.0, 0.04]), width=0.06, frame="world")
    centers = {"body": np.array([0.0, 0.0, 0.04]), "rim": np.array([0.0, -0.045, 0.04]),
               "handle": np.array([0.06, 0.0, 0.04])}
    ctx = HandoverContext("mug", grasp.pose, centers, "handle", LOC, HAND,
                          up_world=upright_axis_world("mug", centers))
    return grasp, ctx


def test_upright_axis_from_parts():
    _, ctx = _mug_lying()
    assert np.allclose(ctx.up_world, [0.0, -1.0, 0.0])
    assert np.allclose(upright_axis_world("hammer", {}), [0, 0, 1])


def test_upright_turns_a_lying_mug_upright_and_keeps_facing():
    grasp, ctx = _mug_lying()
    ch = constrained_handover_pose(grasp, ctx)
    up = _apply(ch.plan, ctx, ctx.up_world)
    assert angle_between_deg(up, [0, 0, 1]) <= 15.0
    facing = angle_between_deg(_apply(ch.plan, ctx, ctx.part_centers_world["handle"] - ctx.grasp_center), HAND - LOC)
    assert facing <= 45.0
    assert ch.feasible and {"upright", "human_part_facing"} <= set(ch.plan.constraints)
    assert np.allclose(np.asarray(ch.plan.gripper2world)[:3, 3], LOC)


def test_paper_rule_alone_ignores_upright_for_some_roll():
    """The paper's axis rule fixes only the human axis: with a roll preference it may tilt the mug; the
    upright constraint is what guarantees the opening stays up."""
    grasp, ctx = _mug_lying()
    tilts = []
    from llm_handover.handover.constraints import candidate_rotations

    for D in candidate_rotations(ctx)[:24]:
        tilts.append(angle_between_deg(D @ ctx.up_world, [0, 0, 1]))
    assert max(tilts) > 90.0  # some rolls present it upside down
    r = Upright().evaluate(ctx, np.eye(3))[0]
    assert not r.satisfied and r.value_deg == pytest.approx(90.0)


def test_sharp_away_points_the_blade_away():
    # a knife held by the blade near the handle; the human takes the handle
    grasp = Grasp(_top_down([0.02, 0.0, 0.01]), width=0.02, frame="world")
    centers = {"handle": np.array([-0.06, 0.0, 0.01]), "blade": np.array([0.08, 0.0, 0.005])}
    ctx = HandoverContext("knife", grasp.pose, centers, "handle", LOC, HAND)
    ch = constrained_handover_pose(grasp, ctx)
    blade = _apply(ch.plan, ctx, centers["blade"] - centers["handle"])
    assert angle_between_deg(blade, HAND - LOC) >= 90.0
    assert ch.feasible and "sharp_away:blade" in ch.plan.constraints
    # as it lies (blade toward the human, +x) the constraint fails; turned 180 deg about z it holds
    assert not SharpAway().evaluate(ctx, np.eye(3))[0].satisfied
    assert SharpAway().evaluate(ctx, np.diag([-1.0, -1.0, 1.0]))[0].satisfied


def test_sharp_part_taken_by_the_human_is_not_constrained():
    grasp = Grasp(_top_down([0.0, 0.0, 0.01]), width=0.02, frame="world")
    centers = {"handle": np.array([-0.06, 0.0, 0.01]), "tip": np.array([0.1, 0.0, 0.01]),
               "shaft": np.array([0.05, 0.0, 0.01])}
    ctx = HandoverContext("screwdriver", grasp.pose, centers, "tip", LOC, HAND)
    assert not SharpAway().applies(ctx)


def test_human_part_facing_limit():
    grasp = Grasp(_top_down([0.0, 0.0, 0.02]), width=0.03, frame="world")
    centers = {"handle": np.array([-0.1, 0.0, 0.02]), "head": np.array([0.0, 0.0, 0.02])}
    ctx = HandoverContext("hammer", grasp.pose, centers, "handle", LOC, HAND)
    r0 = HumanPartFacing().evaluate(ctx, np.eye(3))[0]  # handle points -x, the human is +x
    assert not r0.satisfied and r0.value_deg == pytest.approx(180.0)
    ch = constrained_handover_pose(grasp, ctx)
    assert ch.checks[-1].name == "human_part_facing" and ch.checks[-1].value_deg <= 45.0


def test_reachability_callback_is_respected():
    grasp, ctx = _mug_lying()
    seen = []

    def only_third(T):
        seen.append(T)
        return len(seen) == 3

    ch = constrained_handover_pose(grasp, ctx, reachable=only_third)
    assert ch.reachable and ch.n_reachability_checks == 3
    assert np.allclose(np.asarray(ch.plan.gripper2world), seen[2])
    none = constrained_handover_pose(grasp, ctx, reachable=lambda T: False, max_reachability_checks=5)
    assert not none.reachable and not none.feasible and none.n_reachability_checks == 5


def test_make_constraints_by_name():
    assert [c.name for c in make_constraints()] == ["upright", "sharp_away", "human_part_facing"]
    assert make_constraints("none") == ()
    (u,) = make_constraints("upright", upright={"max_tilt_deg": 5.0})
    assert u.max_tilt_deg == 5.0
    with pytest.raises(ConfigError, match="known: upright"):
        make_constraints("upside_down")
    with pytest.raises(ConfigError, match="bad settings"):
        make_constraints("upright", upright={"tilt": 3})


def test_bad_context_is_a_typed_error():
    grasp = Grasp(_top_down([0.0, 0.0, 0.02]), width=0.03, frame="world")
    with pytest.raises(InputError, match="known parts"):
        HandoverContext("hammer", grasp.pose, {"head": np.zeros(3)}, "handle", LOC, HAND)
    with pytest.raises(InputError, match="coincides"):
        HandoverContext("hammer", grasp.pose, {"handle": np.zeros(3)}, "handle", LOC, LOC)


def test_mug_up_axis_from_the_rim_ring_normal_not_the_biased_centres():
    """A mug lying on its side, seen from one side: only an arc of the rim and the near half of the
    body are visible, so rim centre - body centre is tilted; the rim ring's normal (its thinnest PCA
    axis) is the true axis, signed from the body toward the rim."""
    from llm_handover.core.geometry import geometry_from_points
    from llm_handover.handover.constraints import upright_axis_world

    axis = np.array([0.0, 1.0, 0.0])  # the mug's opening points along +y (lying on its side)
    th = np.linspace(0.2 * np.pi, 1.1 * np.pi, 80)  # the visible arc of the rim
    r = 0.04
    rim = np.column_stack([r * np.cos(th), np.full(len(th), 0.09), 0.04 + r * np.sin(th)])
    zs = np.linspace(0.0, 0.09, 20)
    tb = np.linspace(0.3 * np.pi, 0.9 * np.pi, 20)  # the near, upper half of the body
    Z, T = np.meshgrid(zs, tb)
    body = np.column_stack([r * np.cos(T.ravel()), Z.ravel(), 0.04 + r * np.sin(T.ravel())])
    g = {"rim": geometry_from_points(rim, "rim", "world"), "body": geometry_from_points(body, "body", "world")}
    centers = {n: x.center for n, x in g.items()}
    naive = upright_axis_world("mug", centers)
    assert np.degrees(np.arccos(naive @ axis)) > 8  # the biased centre difference
    up = upright_axis_world("mug", centers, {n: x.obb_rotation[:, 2] for n, x in g.items()},
                            {n: x.obb_extent for n, x in g.items()})
    assert np.degrees(np.arccos(np.clip(up @ axis, -1, 1))) < 3
    # a rim that is not ring-like (no flat extent) falls back to the centre difference
    blob = {"rim": np.array([0.03, 0.03, 0.03]), "body": np.array([0.08, 0.08, 0.05])}
    same = upright_axis_world("mug", centers, {n: x.obb_rotation[:, 2] for n, x in g.items()}, blob)
    assert np.allclose(same, naive)


def test_a_lying_mug_is_presented_level_not_just_within_the_limit():
    # a mug lying with its opening along a direction between the solver's 15 deg roll steps
    grasp = Grasp(_top_down([0.0, 0.0, 0.04]), width=0.06, frame="world")
    up = np.array([0.3, -1.0, 0.0]) / np.linalg.norm([0.3, -1.0, 0.0])
    centers = {"body": np.array([0.0, 0.0, 0.04]), "rim": np.array([0.0, 0.0, 0.04]) + 0.045 * up,
               "handle": np.array([0.06, 0.018, 0.04])}
    ctx = HandoverContext("mug", grasp.pose, centers, "handle", LOC, HAND, up_world=up)
    ch = constrained_handover_pose(grasp, ctx)
    assert ch.feasible
    assert angle_between_deg(_apply(ch.plan, ctx, up), [0, 0, 1]) < 3.0


def _cylinder_view(axis, open_toward, seen_from, n=6000, seed=0, radius=0.04, height=0.10):
    """Points and camera-facing normals of an open cup (wall + closed bottom) seen from ``seen_from``:
    the outer wall facing the camera, the inner wall where the view ray passes through the opening, and
    the bottom's outside when it faces the camera. Centre at the origin; ``open_toward`` = +1 puts the
    opening at +axis."""
    rng = np.random.default_rng(seed)
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.cross(a, [0.0, 0.0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(a, u)
    cam = np.asarray(seen_from, float)
    top = open_toward * a * height / 2  # centre of the opening
    P, N = [], []
    for _ in range(n):
        phi, t = rng.uniform(0, 2 * np.pi), rng.uniform(-height / 2, height / 2)
        r_hat = np.cos(phi) * u + np.sin(phi) * v
        p = t * a + radius * r_hat
        if r_hat @ (cam - p) > 0:  # outer wall facing the camera
            P.append(p), N.append(r_hat)
            continue
        p_in = p - 0.003 * r_hat
        d = cam - p_in
        denom = d @ (open_toward * a)
        if denom > 1e-9:  # inner wall: seen if the ray to the camera leaves through the opening
            s = ((top - p_in) @ (open_toward * a)) / denom
            q = p_in + s * d
            if s > 0 and np.linalg.norm(q - top) < radius - 0.003:
                P.append(p_in), N.append(-r_hat)
    bottom = -open_toward * a
    if bottom @ (cam - bottom * height / 2) > 0:
        for _ in range(n // 10):  # about the bottom's share of points in the lying-mug views of the data sets
            rr, phi = radius * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
            P.append(bottom * height / 2 + rr * (np.cos(phi) * u + np.sin(phi) * v)), N.append(bottom)
    return np.array(P), np.array(N)


@pytest.mark.parametrize("open_toward", [1, -1])
@pytest.mark.parametrize("seen_from", [(0.3, 0.15, 0.3), (0.0, 0.4, 0.25), (-0.3, -0.2, 0.3)])
def test_container_axis_of_a_lying_cup_points_to_its_opening(open_toward, seen_from):
    from llm_handover.handover.constraints import container_axis_world

    axis = np.array([0.0, 1.0, 0.0])
    P, N = _cylinder_view(axis, open_toward, seen_from)
    res = container_axis_world(P, N)
    assert res is not None and res.wall_fraction > 0.6
    assert angle_between_deg(res.up_world, open_toward * axis) < 3.0, res
    assert res.sign_cue in ("inner wall", "outside bottom")


def test_container_axis_of_a_standing_cup_and_a_non_cylinder():
    from llm_handover.handover.constraints import container_axis_world

    P, N = _cylinder_view([0.0, 0.0, 1.0], 1, (0.3, 0.1, 0.35))
    res = container_axis_world(P, N)
    assert res is not None and angle_between_deg(res.up_world, [0, 0, 1]) < 3.0 and res.sign_cue == "inner wall"
    # a box's faces are not a cylinder: no axis rather than a wrong one
    rng = np.random.default_rng(1)
    faces = np.repeat(np.eye(3), 300, axis=0) * rng.choice([-1.0, 1.0], size=(900, 1))
    assert container_axis_world(rng.normal(size=(900, 3)) * 0.03, faces) is None
    with pytest.raises(InputError, match="normals"):
        container_axis_world(P, N[:-1])


def test_noisy_normals_fall_back_to_a_hinted_axis_signed_by_the_inner_wall():
    from llm_handover.handover.constraints import container_axis_world

    # a standing cup seen from above with normals as noisy as real depth: no axis from the normals, the
    # table normal as the hint, the inside seen through the opening gives the sign -- also for a hint
    # pointing down (a rim mislabelled below the body, as on a real capture)
    P, N = _cylinder_view([0.0, 0.0, 1.0], 1, (0.05, 0.05, 0.45))
    rng = np.random.default_rng(4)
    noisy = N + rng.normal(scale=0.9, size=N.shape)
    assert container_axis_world(P, noisy) is None
    for hint in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]):
        res = container_axis_world(P, noisy, axis_hint_world=np.array(hint))
        assert res is not None and res.sign_cue == "inner wall (hinted axis)"
        assert angle_between_deg(res.up_world, [0, 0, 1]) < 1e-6


def _inner_floor(open_toward, seen_from, n=1500, seed=0, radius=0.04, height=0.10):
    """The inner floor of the cup of :func:`_cylinder_view` (axis z) where it is seen through the opening."""
    rng = np.random.default_rng(seed)
    a = np.array([0.0, 0.0, float(open_toward)])
    floor, top, cam = -a * (height / 2 - 0.004), a * height / 2, np.asarray(seen_from, float)
    P = []
    for _ in range(n):
        rr, phi = (radius - 0.003) * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
        p = floor + rr * np.array([np.cos(phi), np.sin(phi), 0.0])
        d = cam - p
        if d @ a <= 0:
            continue
        q = p + ((top - p) @ a) / (d @ a) * d  # where the ray to the camera crosses the opening's plane
        if np.linalg.norm(q - top) < radius - 0.003:
            P.append(p)
    return np.array(P), np.tile(a, (len(P), 1))


def test_a_steep_view_into_a_cup_is_signed_by_its_floor():
    """Seen steeply from above, a cup's inner wall is in view from rim to floor and its points straddle
    the centroid (the real capture mug_2); the floor seen inside the wall is the closed end. Upside down,
    the outside of the bottom faces the camera at the other end: signed away from it as well."""
    from llm_handover.handover.constraints import container_axis_world

    cam = (0.03, 0.02, 0.5)
    rng = np.random.default_rng(6)
    P, N = _cylinder_view([0.0, 0.0, 1.0], 1, cam)
    Pf, Nf = _inner_floor(1, cam)
    P, N = np.vstack([P, Pf]), np.vstack([N, Nf])
    noisy = N + rng.normal(scale=0.9, size=N.shape)
    for hint in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]):
        res = container_axis_world(P, noisy, axis_hint_world=np.array(hint))
        assert res is not None and res.sign_cue == "end face (hinted axis)", res
        assert angle_between_deg(res.up_world, [0, 0, 1]) < 1e-6
    P, N = _cylinder_view([0.0, 0.0, 1.0], -1, (0.25, 0.1, 0.35))  # upside down: the bottom's outside and the wall in view
    noisy = N + rng.normal(scale=0.9, size=N.shape)
    res = container_axis_world(P, noisy, axis_hint_world=np.array([0.0, 0.0, 1.0]))
    assert res is not None and angle_between_deg(res.up_world, [0, 0, -1]) < 1e-6, res


def test_perceived_up_axis_per_class():
    from llm_handover.core.geometry import geometry_from_points
    from llm_handover.handover.constraints import perceived_up_axis

    rng = np.random.default_rng(5)
    body = geometry_from_points(rng.normal(size=(200, 3)) * [0.04, 0.04, 0.05], "body", frame="world")
    rim = geometry_from_points(rng.normal(size=(200, 3)) * [0.04, 0.04, 0.002] + [0, 0, 0.05], "rim", frame="world")
    assert perceived_up_axis("hammer", {"body": body}) == (None, None)
    # no normals: the parts' rule (rim above the body)
    container, up = perceived_up_axis("mug", {"body": body, "rim": rim})
    assert container is None and angle_between_deg(up, [0, 0, 1]) < 5.0
    # a lying cup's points and normals, the handle's points excluded, the table normal given
    P, N = _cylinder_view([0.0, 1.0, 0.0], -1, (0.3, 0.15, 0.3))
    container, up = perceived_up_axis("mug", {"body": body}, P, N, exclude_points_world=P[:10],
                                      table_normal_world=np.array([0.0, 0.0, 1.0]))
    assert container is not None and angle_between_deg(up, [0, -1, 0]) < 3.0


def test_points_beyond_the_wall_do_not_sign_the_container_axis():
    """The inner side of a lying mug's handle (outside the body, its normals facing the body's axis) is
    not the inside seen through the opening: with the handle's points near the closed end, the axis
    still points to the opening (the inside seen through it signs it), and with no inside in view the
    handle's points alone do not sign it."""
    from llm_handover.handover.constraints import container_axis_world

    axis = np.array([0.0, 1.0, 0.0])
    rng = np.random.default_rng(3)
    # a handle's inner side: 200 points 8-12 mm outside a 40 mm radius, below the body, toward the bottom
    t = rng.uniform(-0.045, -0.01, 200)
    ang = rng.uniform(-0.3, 0.3, 200) - np.pi / 2
    r = rng.uniform(0.048, 0.052, 200)
    H = np.column_stack([r * np.cos(ang), t, r * np.sin(ang)])
    Hn = -np.column_stack([np.cos(ang), np.zeros(200), np.sin(ang)])  # facing the axis
    for seen_from, cue in (((0.3, 0.15, 0.3), "inner wall"), ((0.3, 0.0, 0.3), None)):
        P, N = _cylinder_view(axis, 1, seen_from)
        res = container_axis_world(np.vstack([P, H]), np.vstack([N, Hn]))
        assert res is not None
        if cue:
            assert res.sign_cue == cue and angle_between_deg(res.up_world, axis) < 3.0, res
        else:  # seen square-on: no inside, no bottom in view; the handle must not decide
            assert res.sign_cue != "inner wall", res


def test_batched_scoring_matches_the_one_by_one_score():
    """The solver scores every candidate at once; each key equals :func:`_score`'s on that rotation, and
    the batched Rodrigues / levelling equal their one-matrix versions."""
    from scipy.spatial.transform import Rotation

    from llm_handover.core.transforms import (
        matrices_from_axis_angle,
        matrix_from_axis_angle,
        rotation_between,
        rotations_between,
    )
    from llm_handover.handover.constraints import (
        DEFAULT_CONSTRAINTS,
        _score,
        _scores,
        candidate_stack,
    )

    rng = np.random.default_rng(5)
    axes, angles = rng.normal(size=(20, 3)), rng.uniform(-4, 4, 20)
    axes[3] = 0.0
    assert np.allclose(matrices_from_axis_angle(axes, angles), [matrix_from_axis_angle(a, t) for a, t in zip(axes, angles)],
                       atol=1e-13)
    U = np.vstack([rng.normal(size=(8, 3)), [[0, 0, 2.0], [0, 0, -1.0]]])
    assert np.allclose(rotations_between(U, [0, 0, 1.0]), [rotation_between(u, [0, 0, 1.0]) for u in U], atol=1e-13)
    b = rng.normal(size=3)
    assert np.allclose(rotations_between(U, b), [rotation_between(u, b) for u in U], atol=1e-13)
    for cls, parts, human in (("mug", ("body", "rim", "handle"), "handle"), ("knife", ("handle", "blade"), "handle")):
        R = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
        G = transform_from(R, [0.0, 0.02, 0.05])
        centers = {p: rng.normal(0, 0.05, 3) for p in parts}
        ctx = HandoverContext(cls, G, centers, human, LOC, HAND, up_world=rng.normal(size=3))
        Ds = candidate_stack(ctx)
        assert len(Ds) == (384 if cls == "mug" else 192)
        violated, soft = _scores(ctx, DEFAULT_CONSTRAINTS, Ds, R)
        want = [_score(ctx, DEFAULT_CONSTRAINTS, D, R)[0] for D in Ds]
        assert np.array_equal(violated, [w[0] for w in want])
        assert np.allclose(soft, [w[1] for w in want], rtol=0, atol=1e-9)


def test_a_constraint_without_batched_evaluation_is_scored_one_by_one():
    from dataclasses import dataclass

    @dataclass(frozen=True)
    class HandleLeft:  # a user's own constraint: only ``evaluate``
        priority: int = 2
        name: str = "handle_left"

        def applies(self, ctx):
            return True

        def evaluate(self, ctx, D):
            from llm_handover.handover.constraints import ConstraintResult

            v = D @ (ctx.part_centers_world["handle"] - ctx.grasp_center)
            ang = angle_between_deg(v, [0.0, 1.0, 0.0])
            return [ConstraintResult(self.name, ang <= 30.0, ang, 30.0)]

    grasp = Grasp(_top_down([0.0, 0.0, 0.02]), width=0.03, frame="world")
    centers = {"handle": np.array([-0.1, 0.0, 0.02]), "head": np.array([0.1, 0.0, 0.02])}
    ctx = HandoverContext("hammer", grasp.pose, centers, "head", LOC, HAND)
    ch = constrained_handover_pose(grasp, ctx, constraints=(HandleLeft(), HumanPartFacing()))
    assert [c.name for c in ch.checks] == ["handle_left", "human_part_facing"]
    handle = _apply(ch.plan, ctx, centers["handle"] - ctx.grasp_center)
    assert ch.checks[0].satisfied and angle_between_deg(handle, [0, 1, 0]) <= 30.0  # wins over facing
    assert not ch.checks[1].satisfied
