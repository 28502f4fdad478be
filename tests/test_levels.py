"""``deform: levels``: feathers on their own level sets (farmcoat/levels.py).

Held-in cases with exact counts (no intersecting feather pairs, no vertex inside the body),
determinism (a permuted or culled subset of roots gives the same feathers bit for bit; 1 or 2
threads), the culling bound, and ``deform: field`` unchanged beside it.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import farmcoat as fc
from farmcoat.coat import CoatInputs, Roots, Surface, grow
from farmcoat.feather import Template
from farmcoat.levels import LevelPlan, levels_deform


def _coat(V, F, count=160, scale=0.3, template="contour"):
    surface = Surface(V, F)
    spec = CoatInputs(
        Template.builtin(template),
        np.array([0, 40]),
        np.array([[0, 0, -1.0], [1.0, 0.2, 0.0]]),
        n1=0.3,
        n2=0.05,
        k1=8,
        k2=8,
        b=0.01,
        roots=Roots("count", count),
        scale=scale,
    )
    return surface, spec


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3)
    return _coat(m.vertices, m.faces)


@pytest.fixture(scope="module")
def bumpy():
    m = trimesh.creation.icosphere(subdivisions=3)
    V = m.vertices * (1 + 0.15 * np.sin(3 * m.vertices[:, :1]) * np.cos(2 * m.vertices[:, 1:2]))
    return _coat(V, m.faces)


@pytest.fixture(scope="module")
def torus():
    m = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=48, minor_sections=24)
    return _coat(m.vertices, m.faces)


def _levels(surface, spec, roots=None, cull=None, plan=None):
    spec = CoatInputs(**{**spec.__dict__, "deform": "levels"})
    return grow(surface, spec, roots=roots, cull=cull, plan=plan)


def _plan(surface, spec, **options):
    g = grow(surface, spec)
    return g, LevelPlan.build(
        surface.vertices,
        surface.faces,
        surface.normals,
        g.tangents,
        g.scales * float(spec.scale),
        g.roots,
        spec.template,
        **options,
    )


@pytest.mark.parametrize("case", ["sphere", "bumpy", "torus"])
def test_no_pairs_and_nothing_inside(case, request):
    from farmcoat.measure import feather_pairs, inside

    surface, spec = request.getfixturevalue(case)
    g = _levels(surface, spec)
    P = g.feathers
    assert P.shape == (len(g.roots), len(spec.template.vertices), 3) and np.isfinite(P).all()
    assert len(feather_pairs(P, spec.template.faces, spec.template.base)) == 0
    outer = np.delete(np.arange(P.shape[1]), spec.template.base)
    assert not inside(surface.vertices, surface.faces, P[:, outer].reshape(-1, 3)).any()
    # the field-line coat on the same roots does intersect: the case is not trivial
    field = grow(surface, spec)
    assert len(feather_pairs(field.feathers, spec.template.faces, spec.template.base)) > 0


def test_thick_template_no_pairs(sphere):
    from farmcoat.measure import feather_pairs

    surface, spec = sphere
    spec = CoatInputs(**{**spec.__dict__, "template": Template.builtin("scale")})
    g = _levels(surface, spec)
    assert len(feather_pairs(g.feathers, spec.template.faces, spec.template.base)) == 0


def test_subset_permutation_and_threads_bit_identical(bumpy):
    import numba

    surface, spec = bumpy
    g, plan = _plan(surface, spec)
    full = levels_deform(g.field, spec.template, g.roots, 1.0, plan, surface.vertices, surface.faces)
    rng = np.random.default_rng(3)
    pick = rng.permutation(len(g.roots))[: len(g.roots) // 3]
    part = levels_deform(g.field, spec.template, g.roots[pick], 1.0, plan, surface.vertices, surface.faces)
    assert np.array_equal(part, full[pick])
    # a plan built from the roots in another order holds the same feathers
    perm = rng.permutation(len(g.roots))
    plan2 = LevelPlan.build(
        surface.vertices,
        surface.faces,
        surface.normals,
        g.tangents,
        g.scales * float(spec.scale),
        g.roots[perm],
        spec.template,
    )
    again = levels_deform(g.field, spec.template, g.roots, 1.0, plan2, surface.vertices, surface.faces)
    assert np.array_equal(again, full)
    before = numba.get_num_threads()
    try:
        outs = []
        for n in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(n)
            outs.append(levels_deform(g.field, spec.template, g.roots, 1.0, plan, surface.vertices, surface.faces))
    finally:
        numba.set_num_threads(before)
    assert np.array_equal(outs[0], outs[1]) and np.array_equal(outs[0], full)


def test_culling_keeps_feathers_and_bound_holds(bumpy):
    surface, spec = bumpy
    g, plan = _plan(surface, spec)
    # a moved pose: the bound must hold there too
    V = surface.vertices * np.array([1.1, 0.95, 1.0]) + 0.02 * np.sin(4 * surface.vertices[:, [1, 2, 0]])
    moved = Surface(V, surface.faces)
    full = _levels(moved, spec, roots=g.roots, plan=plan)
    seen = {}

    def cull(centres, radii):
        seen["radii"] = radii
        return centres[:, 0] > 0.1

    part = _levels(moved, spec, roots=g.roots, cull=cull, plan=plan)
    assert 0 < len(part.ids) < len(g.roots)
    assert np.array_equal(part.feathers, full.feathers[part.ids])
    dist = np.linalg.norm(full.feathers - moved.vertices[g.roots][:, None, :], axis=2).max(axis=1)
    assert (dist <= seen["radii"]).all()


def test_field_mode_unchanged(sphere):
    surface, spec = sphere
    g = grow(surface, spec)
    expected = fc.deform(g.field, spec.template, g.roots, g.scales * float(spec.scale))
    assert np.array_equal(g.feathers, expected)
    rigid = grow(surface, CoatInputs(**{**spec.__dict__, "deform": "rigid"}))
    assert np.array_equal(rigid.feathers, fc.rigid(g.field, spec.template, g.roots, g.scales * float(spec.scale)))


def test_unknown_mode_and_foreign_roots(sphere):
    surface, spec = sphere
    with pytest.raises(fc.FarmcoatError, match="field, rigid or levels"):
        grow(surface, CoatInputs(**{**spec.__dict__, "deform": "bent"}))
    g, plan = _plan(surface, spec)
    other = np.setdiff1d(np.arange(len(surface.vertices)), g.roots)[:1]
    with pytest.raises(fc.FarmcoatError, match="not in the plan"):
        levels_deform(g.field, spec.template, other, 1.0, plan, surface.vertices, surface.faces)


def _footprint_points(plan, row, per_edge=8, state=0):
    """Dense samples of a feather's footprint triangles (on the rest surface)."""
    X = (plan.rest_vertices[plan.faces[plan.face[state][row]]] * plan.bary[state][row][..., None]).sum(axis=-2)
    w = np.array([(i, j, per_edge - i - j) for i in range(per_edge + 1) for j in range(per_edge + 1 - i)])
    return X, (w / per_edge) @ X[_TRI].reshape(len(_TRI), 3, 3)


_TRI = Template.builtin("contour").faces


def _overlap(plan, a, b, normals, state=0):
    """Do footprints a and b overlap, seen along their mean root normal? (dense samples of each
    tested against the other's triangles, numpy: independent of the plan's kernel)"""
    n = normals[plan.roots[a]] + normals[plan.roots[b]]
    n /= np.linalg.norm(n)
    u = np.cross(n, [1.0, 0, 0] if abs(n[0]) < 0.9 else [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(n, u)

    def flat(x):
        return np.stack([x @ u, x @ w], axis=-1)

    for p, q in ((a, b), (b, a)):
        _, samples = _footprint_points(plan, p, state=state)
        Xq, _ = _footprint_points(plan, q, state=state)
        pts = flat(samples.reshape(-1, 3))
        T = flat(Xq)[_TRI]  # (T,3,2)
        e0, e1, e2 = T[:, 1] - T[:, 0], T[:, 2] - T[:, 1], T[:, 0] - T[:, 2]
        rel = [pts[:, None] - T[None, :, k] for k in range(3)]
        d = [e[None, :, 0] * r[..., 1] - e[None, :, 1] * r[..., 0] for e, r in zip((e0, e1, e2), rel)]
        inside = ((d[0] >= 0) & (d[1] >= 0) & (d[2] >= 0)) | ((d[0] <= 0) & (d[1] <= 0) & (d[2] <= 0))
        if inside.any():
            return True
    return False


def _face_sharing_pairs(face):
    """Row pairs (P,2) whose footprints share a foot face."""
    owner = np.repeat(np.arange(len(face)), face.shape[1])
    faces = face.reshape(-1)
    order = np.lexsort((owner, faces))
    faces, owner = faces[order], owner[order]
    same = faces[1:] == faces[:-1]
    a, b = owner[1:][same], owner[:-1][same]
    return np.unique(np.sort(np.stack([a, b], 1)[a != b], axis=1), axis=0)


def test_heights_positive_and_overlapping_footprints_on_separate_levels(bumpy):
    """The construction's invariant: feathers whose footprints overlap hold level slots at least
    one apart, and every height is positive. Feathers on a shared foot face with the same slot
    are there only because their footprints do not overlap (checked independently here)."""
    surface, spec = bumpy
    g, plan = _plan(surface, spec)
    assert (plan.height > 0).all()
    pairs = _face_sharing_pairs(plan.face[0])
    assert len(pairs) > 100
    tied = pairs[plan.slot[pairs[:, 0]] == plan.slot[pairs[:, 1]]]
    assert len(tied)  # the refinement frees some face-sharing pairs: the case is not trivial
    assert not any(_overlap(plan, i, j, surface.normals) for i, j in tied)
    # and without the refinement every face-sharing pair is on separate levels
    _, coarse = _plan(surface, spec, overlap=False)
    assert (coarse.slot[pairs[:, 0]] != coarse.slot[pairs[:, 1]]).all()
    assert coarse.degree.sum() > plan.degree.sum()


def _clearance(V, N, reach):
    from farmcoat import _levels_kernels as K
    from farmcoat.levels import CONE, CONE_EDGE, _vertex_grid

    out = np.full(len(V), np.inf)
    origin, cell, dims, ptr, idx = _vertex_grid(V, reach)
    K.clearance_kernel(out, V, N, reach, origin, cell, dims, ptr, idx, CONE, CONE_EDGE)
    return out


def test_clearance_grid_matches_brute_force():
    from farmcoat.levels import CONE, CONE_EDGE

    rng = np.random.default_rng(11)
    V = rng.uniform(-1, 1, size=(400, 3)) * [1.0, 1.0, 0.2]
    N = rng.normal(size=(400, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    reach = rng.uniform(0, 0.5, size=400)
    reach[::7] = 0.0
    d = V[None, :, :] - V[:, None, :]
    dist = np.linalg.norm(d, axis=-1)
    along = np.einsum("vud,vd->vu", d, N)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.minimum(1, (along / dist - CONE_EDGE) / (CONE - CONE_EDGE))
        w = s * s * (3 - 2 * s)
        eff = np.where((dist < reach[:, None]) & (along > CONE_EDGE * dist), dist / w, np.inf)
    assert np.allclose(_clearance(V, N, reach), eff.min(axis=1), rtol=1e-12, atol=0)


def test_clearance_is_continuous_as_a_layer_enters_the_cone():
    # A vertex u passes sideways over v (normal +z) at height 0.2: it enters v's cone of "in
    # front" and leaves it. The clearance factor min(1, out / reach) never jumps.
    xs = np.linspace(-0.6, 0.6, 2401)
    reach = np.array([0.5, 0.0])
    N = np.array([[0, 0, 1.0], [0, 0, -1.0]])
    rho = []
    for x in xs:
        V = np.array([[0, 0, 0.0], [x, 0, 0.2]])
        rho.append(min(1.0, _clearance(V, N, reach)[0] / reach[0]))
    rho = np.array(rho)
    assert rho.min() < 0.5 and rho[0] == 1.0 and rho[-1] == 1.0  # it does squash, and lets go
    assert np.abs(np.diff(rho)).max() < 0.01  # steps of 0.0005 move it by less than 0.01


def test_foot_points_are_the_closest_points_of_each_patch():
    """The accelerated kernel (bounding spheres, a slab in x, a seed face) gives exactly the brute
    force: BFS patch, closest point over every patch face, ties to the first face in BFS order."""
    from farmcoat import _levels_kernels as K
    from farmcoat.levels import _adjacency

    m = trimesh.creation.icosphere(subdivisions=3)
    V, F = np.asarray(m.vertices), np.asarray(m.faces, np.int64)
    vf_ptr, vf_idx, FF = _adjacency(F, len(V))
    ptr, idx = FF.indptr.astype(np.int64), FF.indices.astype(np.int64)
    rng = np.random.default_rng(5)
    roots = rng.choice(len(V), 12, replace=False).astype(np.int64)
    radius = rng.uniform(0.3, 0.8, size=12)
    # targets: near and on the surface, and the roots themselves (exact ties at a vertex)
    targets = V[roots][:, None, :] + rng.normal(scale=0.15, size=(12, 30, 3))
    targets[:, 0] = V[roots]
    face = np.zeros((12, 30), np.int64)
    bary = np.zeros((12, 30, 3))
    K.foot_points(V, F, vf_ptr, vf_idx, ptr, idx, roots, radius, targets, face, bary)
    for i, w in enumerate(roots):
        queue = list(vf_idx[vf_ptr[w] : vf_ptr[w + 1]])
        seen = set(queue)
        head = 0
        while head < len(queue):
            f = queue[head]
            head += 1
            for g in idx[ptr[f] : ptr[f + 1]]:
                if g not in seen and (np.linalg.norm(V[F[g]] - V[w], axis=1) ** 2 <= radius[i] ** 2).all():
                    seen.add(g)
                    queue.append(g)
        for j in range(30):
            p = targets[i, j]
            d = []
            for f in queue:
                u, v, t = K._closest_bary(p, *V[F[f]])
                x = u * V[F[f, 0]] + v * V[F[f, 1]] + t * V[F[f, 2]] - p
                d.append(x @ x)
            assert face[i, j] == queue[int(np.argmin(d))]


def test_cached_plan_equals_the_built_one_and_follows_its_inputs(bumpy, tmp_path, monkeypatch):
    import dataclasses

    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    surface, spec = bumpy
    g = grow(surface, spec)
    args = (surface.vertices, surface.faces, surface.normals, g.tangents, g.scales * 0.3, g.roots, spec.template)
    built = LevelPlan.build(*args)
    first = LevelPlan.cached(*args)
    assert len(list(tmp_path.glob("levels-*.npz"))) == 1
    monkeypatch.setattr(LevelPlan, "build", classmethod(lambda *a, **k: pytest.fail("built again")))
    again = LevelPlan.cached(*args)
    for f in dataclasses.fields(LevelPlan):
        for plan in (first, again):
            a, b = getattr(built, f.name), getattr(plan, f.name)
            assert type(a) is type(b) and np.array_equal(a, b), f.name
            if isinstance(a, np.ndarray):
                assert a.dtype == b.dtype
    P = levels_deform(g.field, spec.template, g.roots, 1.0, built, surface.vertices, surface.faces)
    Q = levels_deform(g.field, spec.template, g.roots, 1.0, again, surface.vertices, surface.faces)
    assert np.array_equal(P, Q)
    # another input (a root fewer), or another option: a new entry, not the stored plan
    monkeypatch.undo()
    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    LevelPlan.cached(*args[:5], g.roots[1:], spec.template)
    LevelPlan.cached(*args, delta=0.03)
    assert len(list(tmp_path.glob("levels-*.npz"))) == 3
    # The key states' fields made only on a miss, a key standing for them: the same plan.
    made = []
    lazy = (*args[:3], None, None, *args[5:])

    def fields():
        made.append(1)
        return args[3], args[4]

    by_key = LevelPlan.cached(*lazy, fields=fields, fields_key="k1")
    assert made == [1] and np.array_equal(by_key.height, built.height) and np.array_equal(by_key.roots, built.roots)
    LevelPlan.cached(*lazy, fields=fields, fields_key="k1")
    assert made == [1]  # found: not made again
    with pytest.raises(ValueError, match="tangents and scales, or fields"):
        LevelPlan.cached(*args, fields=fields, fields_key="k2")
    with pytest.raises(ValueError, match="tangents and scales, or fields"):
        LevelPlan.cached(*lazy)


def test_max_stem_leaves_out_the_feathers_that_float_and_settles_the_rest(bumpy):
    """With max_stem, no kept feather's base floats higher than that (in feather lengths); the kept
    roots are a subset of the placement in its order, and the others settle."""
    surface, spec = bumpy
    g, free = _plan(surface, spec)
    t = spec.template
    extent = float(np.linalg.norm(t.vertices - t.vertices[t.base], axis=1).max())

    def stems(plan):
        return plan.height[0][:, t.base] / (g.scales[plan.roots] * float(spec.scale) * extent)

    limit = float(np.percentile(stems(free), 60))  # a limit that this coat's plan exceeds
    assert (stems(free) > limit).any()
    _, held = _plan(surface, spec, max_stem=limit)
    assert (stems(held) <= limit).all()
    assert len(held.roots) < len(free.roots)
    assert np.isin(held.roots, free.roots).all()
    order = {int(r): i for i, r in enumerate(free.roots)}
    assert np.all(np.diff([order[int(r)] for r in held.roots]) > 0)  # in the placement's order
    # the others settle: a plan of only the kept roots without the limit is the same plan
    again = LevelPlan.build(
        surface.vertices, surface.faces, surface.normals, g.tangents, g.scales * float(spec.scale), held.roots, t
    )
    assert np.array_equal(again.slot, held.slot) and np.array_equal(again.height, held.height)


def test_max_stem_in_a_job():
    from pathlib import Path

    from farmcoat.errors import FarmcoatError
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot

    scales = Path(__file__).resolve().parents[1] / "jobs" / "scales.yaml"
    job = load_job(scales, {"render": None, "coats.0.deform": "levels", "coats.0.max_stem": 0.5})
    shot = Shot(job, frames=[1])
    kept = shot.coat_roots(0)
    assert len(kept) < len(shot.root_indices[0])
    from farmcoat.pipeline import frame_coat

    grown = frame_coat(shot, 1).grown[0]
    assert np.array_equal(grown.roots, kept)
    with pytest.raises(FarmcoatError, match=r"coats\[0\]\.max_stem: max_stem needs deform: levels"):
        load_job(scales, {"coats.0.max_stem": 0.5})
    with pytest.raises(FarmcoatError, match=r"coats\[0\]\.max_stem"):
        load_job(scales, {"coats.0.deform": "levels", "coats.0.max_stem": -1})


def _turned(g, spec, degrees, shrink):
    """The coat's rest tangents turned by ``degrees`` about the normals, scales times ``shrink``:
    another key state."""
    a = np.radians(degrees)
    U = np.cross(g.tangents, g.surface.normals)
    return np.cos(a) * g.tangents + np.sin(a) * U, g.scales * float(spec.scale) * shrink


def test_key_states_each_keep_the_guarantee_and_feet_follow_the_keys(bumpy):
    """A plan over two key states (the keys turned 12 degrees and shrunk): in each state, feathers
    whose footprints overlap hold separate slots and the coat has no intersecting pair and
    nothing inside; one slot per feather for both; each foot moves at most twice as far as its
    laid template point (it follows it, and never jumps across the body)."""
    from farmcoat.measure import feather_pairs, inside

    surface, spec = bumpy
    g = grow(surface, spec)
    T1, s1 = _turned(g, spec, 12.0, 0.9)
    args = (surface.vertices, surface.faces, surface.normals)
    plan = LevelPlan.build(
        *args, np.stack([g.tangents, T1]), np.stack([g.scales * float(spec.scale), s1]), g.roots, spec.template
    )
    assert plan.face.shape[:2] == (2, len(g.roots)) and plan.slot.shape == (len(g.roots),)
    outer = np.delete(np.arange(len(spec.template.vertices)), spec.template.base)
    coats = []
    for state in (0, 1):
        pairs = _face_sharing_pairs(plan.face[state])
        tied = pairs[plan.slot[pairs[:, 0]] == plan.slot[pairs[:, 1]]]
        assert not any(_overlap(plan, i, j, surface.normals, state) for i, j in tied)
        P = levels_deform(g.field, spec.template, g.roots, 1.0, plan, *args[:2], state)
        assert len(feather_pairs(P, spec.template.faces, spec.template.base)) == 0
        assert not inside(surface.vertices, surface.faces, P[:, outer].reshape(-1, 3)).any()
        coats.append(P)
    assert not np.allclose(coats[0], coats[1])  # the second state's feathers really turned
    t = spec.template.vertices
    U0, U1 = np.cross(g.tangents, surface.normals), np.cross(T1, surface.normals)
    s0 = g.scales * float(spec.scale)
    r = g.roots
    laid0 = s0[r][:, None, None] * (t[None, :, :1] * U0[r][:, None] + t[None, :, 1:2] * g.tangents[r][:, None])
    laid1 = s1[r][:, None, None] * (t[None, :, :1] * U1[r][:, None] + t[None, :, 1:2] * T1[r][:, None])
    X = [(plan.rest_vertices[plan.faces[plan.face[k]]] * plan.bary[k][..., None]).sum(axis=-2) for k in (0, 1)]
    moved = np.linalg.norm(X[1] - X[0], axis=-1)
    assert (moved <= 2 * np.linalg.norm(laid1 - laid0, axis=-1) + 1e-12).all()
    # the first state alone is the plan of one state
    one = LevelPlan.build(*args, g.tangents, g.scales * float(spec.scale), g.roots, spec.template)
    assert np.array_equal(one.face[0], plan.face[0]) and np.array_equal(one.bary[0], plan.bary[0])


def test_a_state_between_the_plans_follows_from_the_one_before(bumpy):
    """A frame whose keys lie between the plan's states gets its footprint followed from the held
    state before it (``LevelPlan.footprint``), as the next held state was: so frames running into
    the next held state arrive at it exactly, and in between the feathers lie between."""
    surface, spec = bumpy
    g = grow(surface, spec)
    states = [_turned(g, spec, a, k) for a, k in ((0.0, 1.0), (12.0, 0.9))]
    plan = LevelPlan.build(
        surface.vertices,
        surface.faces,
        surface.normals,
        np.stack([T for T, _ in states]),
        np.stack([s for _, s in states]),
        g.roots,
        spec.template,
    )
    rows = np.arange(len(g.roots))
    face, bary, height = plan.footprint(spec.template, rows, *states[1], seed=0)
    assert np.array_equal(face, plan.face[1]) and np.array_equal(bary, plan.bary[1])
    assert np.array_equal(height, plan.height[1])
    between = _turned(g, spec, 6.0, 0.95)
    P = levels_deform(g.field, spec.template, g.roots, 1.0, plan, surface.vertices, surface.faces, (*between, 0))
    ends = [
        levels_deform(g.field, spec.template, g.roots, 1.0, plan, surface.vertices, surface.faces, k) for k in (0, 1)
    ]
    step = np.linalg.norm(ends[1] - ends[0], axis=-1).max()
    assert np.linalg.norm(P - ends[0], axis=-1).max() < step and np.linalg.norm(P - ends[1], axis=-1).max() < step


def test_a_job_with_moving_keys_plans_each_frames_state():
    """In a job whose keys move, the plan holds the key state of each of the job's frames (equal
    states once), frames between them are followed from the one before, and a job whose keys
    stand still plans one state."""
    from pathlib import Path

    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat

    scales = Path(__file__).resolve().parents[1] / "jobs" / "scales.yaml"
    keys = "coats.0.keys.1.curve"
    moving = [
        {"frame": 1, "direction": [0, 1, 0], "length": 2.0},
        {"frame": 5, "direction": [0.5, 1, 0], "length": 1.6},
    ]
    job = load_job(scales, {"render": None, "frames": "1,3,5-6", "coats.0.deform": "levels", keys: moving})
    shot = Shot(job)
    assert shot.plan(0).face.shape[0] == 3  # frames 1, 3 and 5; 6 holds 5's keys
    assert [shot.level_state(0, f) for f in (1, 3, 5, 6)] == [0, 1, 2, 2]
    T, s, seed = shot.level_state(0, 2)
    assert seed == 0 and T.shape == shot.surface.normals.shape  # frame 2 follows frame 1
    assert shot.level_state(0, 4)[2] == 1  # and frame 4 frame 3
    coats = {f: frame_coat(shot, f).grown[0].feathers for f in (1, 2, 3)}
    assert not np.array_equal(coats[1], coats[3])
    step = np.linalg.norm(coats[3] - coats[1], axis=-1).max()
    assert np.linalg.norm(coats[2] - coats[1], axis=-1).max() < step
    still = Shot(load_job(scales, {"render": None, "frames": "1-3", "coats.0.deform": "levels"}))
    assert still.plan(0).face.shape[0] == 1 and still.level_state(0, 2) == 0


def test_greedy_cover_of_known_graphs():
    """The cover holds an end of every edge; on graphs with a known best it finds it."""
    from farmcoat.levels import greedy_cover

    def cover(pairs, n, ties=()):
        return np.flatnonzero(greedy_cover(np.array(pairs, np.int64).reshape(-1, 2), n, ties)).tolist()

    assert cover([[0, 1], [0, 2], [0, 3], [0, 4]], 5) == [0]  # a star: its centre
    assert cover([[0, 1], [1, 2], [2, 3], [3, 4]], 5) == [1, 3]  # a path of five
    assert len(cover([[0, 1], [1, 2], [0, 2]], 3)) == 2  # a triangle needs two
    assert cover([], 4) == []
    # one edge: the higher node, unless a tie key says otherwise
    assert cover([[0, 1]], 2) == [1]
    assert cover([[0, 1]], 2, (np.array([5, 1]),)) == [0]
    rng = np.random.default_rng(3)
    pairs = rng.integers(0, 60, (200, 2))
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    taken = greedy_cover(pairs, 60)
    assert (taken[pairs[:, 0]] | taken[pairs[:, 1]]).all()
    assert np.array_equal(taken, greedy_cover(pairs[::-1], 60))  # whatever the order of the pairs


@pytest.fixture(scope="module")
def wrinkled():
    """A body wrinkled so sharply that the plan's coat meets itself and dips into the body at rest."""
    m = trimesh.creation.icosphere(subdivisions=3)
    V = m.vertices * (1 + 0.3 * np.sin(5 * m.vertices[:, :1]) * np.cos(5 * m.vertices[:, 1:2]))
    return _coat(V, m.faces, count=600, scale=0.4)


def test_untangle_leaves_out_the_tangled_feathers_and_keeps_the_rest_bit_for_bit(wrinkled):
    """With ``untangle``, in each of two key states, the rest coat has no intersecting pair and no
    vertex inside the body; the kept feathers are the plan's without it, bit for bit; every
    feather left out was inside or in a pair, and fewer go than there were pairs."""
    from farmcoat.measure import feather_pairs, inside

    surface, spec = wrinkled
    t = spec.template
    g = grow(surface, spec)
    states = [_turned(g, spec, a, k) for a, k in ((0.0, 1.0), (10.0, 0.9))]
    args = (surface.vertices, surface.faces, surface.normals)
    Ts, ss = np.stack([T for T, _ in states]), np.stack([s for _, s in states])
    plain = LevelPlan.build(*args, Ts, ss, g.roots, t)
    clean = LevelPlan.build(*args, Ts, ss, g.roots, t, untangle=True)
    keep = np.isin(plain.roots, clean.roots)
    assert np.array_equal(plain.roots[keep], clean.roots)
    outer = np.delete(np.arange(len(t.vertices)), t.base)
    tangled = np.zeros(len(plain.roots), bool)
    total = 0
    for state in (0, 1):
        P, Q = plain.feathers_at(state), clean.feathers_at(state)
        pairs = feather_pairs(P, t.faces, t.base)
        ins = inside(surface.vertices, surface.faces, P[:, outer].reshape(-1, 3)).reshape(len(P), -1).any(axis=1)
        assert len(pairs) and ins.any()  # the case is not trivial
        tangled[pairs.reshape(-1)] = True
        tangled |= ins
        total += len(pairs) + int(ins.sum())
        assert np.array_equal(P[keep], Q)
        assert len(feather_pairs(Q, t.faces, t.base)) == 0
        assert not inside(surface.vertices, surface.faces, Q[:, outer].reshape(-1, 3)).any()
        # and grown on a frame at rest, the kept coat is the rest coat
        R = levels_deform(g.field, t, clean.roots, 1.0, clean, *args[:2], state)
        assert np.array_equal(R, Q)
    assert (tangled[~keep]).all() and 0 < (~keep).sum() < total
    # the plan's other fields follow the kept rows
    assert np.array_equal(clean.row_of[clean.roots], np.arange(len(clean.roots)))
    assert np.array_equal(clean.slot, plain.slot[keep]) and np.array_equal(clean.hmax, plain.hmax[keep])
    assert np.array_equal(clean.radii(surface.vertices, clean.roots), plain.radii(surface.vertices, clean.roots))
    assert LevelPlan.build(*args, Ts, ss, g.roots[:0], t, untangle=True).roots.size == 0  # no feathers at all


def test_untangle_in_a_job():
    """A job's ``untangle`` needs deform: levels; with it the frame's coat grows the plan's roots."""
    from pathlib import Path

    from farmcoat.errors import FarmcoatError
    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot, frame_coat
    from farmcoat.quality import deform_overrides

    scales = Path(__file__).resolve().parents[1] / "jobs" / "scales.yaml"
    job = load_job(scales, {"render": None, "coats.0.deform": "levels", "coats.0.untangle": True})
    shot = Shot(job, frames=[1])
    assert np.array_equal(frame_coat(shot, 1).grown[0].roots, shot.coat_roots(0))
    assert deform_overrides(job, "field")["coats.0.untangle"] is False
    with pytest.raises(FarmcoatError, match=r"coats\[0\]\.untangle: untangle needs deform: levels"):
        load_job(scales, {"coats.0.untangle": True})
    with pytest.raises(FarmcoatError, match=r"coats\[0\]\.untangle"):
        load_job(scales, {"coats.0.deform": "levels", "coats.0.untangle": "sometimes"})


def test_untangle_yields_to_another_coat(wrinkled):
    """Given another coat in a pose, ``untangle`` also leaves out the feathers that meet it: none of
    the kept ones does, and those are the plan's without untangle, bit for bit."""
    from farmcoat.measure import cross_pairs, feather_pairs

    surface, spec = wrinkled
    t = spec.template
    g = grow(surface, spec)
    other = grow(surface, CoatInputs(**{**spec.__dict__, "roots": Roots("count", 150), "scale": 0.5}))
    coat = (other.feathers, other.spec.template.faces, other.spec.template.base)
    args = (surface.vertices, surface.faces, surface.normals, g.tangents, g.scales * float(spec.scale), g.roots, t)
    plain = LevelPlan.build(*args)
    alone = LevelPlan.build(*args, untangle=True)
    beside = LevelPlan.build(*args, untangle=True, poses=[(0, surface.vertices, surface.normals, [coat])])
    assert len(cross_pairs(alone.feathers_at(0), t.faces, *coat[:2], t.base, coat[2]))  # not trivial
    assert len(cross_pairs(beside.feathers_at(0), t.faces, *coat[:2], t.base, coat[2])) == 0
    assert len(feather_pairs(beside.feathers_at(0), t.faces, t.base)) == 0
    assert 0 < len(beside.roots) < len(alone.roots)
    keep = np.isin(plain.roots, beside.roots)
    assert np.array_equal(plain.feathers_at(0)[keep], beside.feathers_at(0))


def test_an_untangling_coat_yields_to_the_coats_before_it_and_to_those_that_do_not_untangle():
    from pathlib import Path

    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot

    quills = Path(__file__).resolve().parents[1] / "jobs" / "quills.yaml"
    levels = {"render": None, "coats.0.deform": "levels", "coats.1.deform": "levels"}
    shot = Shot(load_job(quills, {**levels, "coats.1.untangle": True}), frames=[1])
    assert shot._yields_to(1) == [0]
    shot = Shot(load_job(quills, {**levels, "coats.0.untangle": True}), frames=[1])
    assert shot._yields_to(0) == [1]  # the fur does not untangle: the quills must not meet it
    shot = Shot(load_job(quills, {**levels, "coats.0.untangle": True, "coats.1.untangle": True}), frames=[1])
    assert shot._yields_to(0) == [] and shot._yields_to(1) == [0]


def test_a_plan_edited_in_the_cache_is_built_anew(bumpy, tmp_path, monkeypatch):
    """A plan entry whose roots were cut to 3 (its digest left as it was) is a miss: the plan is
    built again, equal to the first, and stored again; so is one stored before the digest."""
    import dataclasses

    from tests.test_diskcache import edit, npy, stored

    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    surface, spec = bumpy
    g = grow(surface, spec)
    args = (surface.vertices, surface.faces, surface.normals, g.tangents, g.scales * 0.3, g.roots, spec.template)
    first = LevelPlan.cached(*args)
    (entry,) = tmp_path.glob("levels-*.npz")
    builds = []
    build = LevelPlan.build
    monkeypatch.setattr(LevelPlan, "build", classmethod(lambda cls, *a, **k: builds.append(1) or build(*a, **k)))
    for tamper in (lambda: edit(entry, roots=npy(first.roots[:3])), lambda: np.savez(entry, **stored(entry))):
        tamper()
        again = LevelPlan.cached(*args)
        for f in dataclasses.fields(LevelPlan):
            assert np.array_equal(getattr(again, f.name), getattr(first, f.name)), f.name
        np.testing.assert_array_equal(stored(entry)["roots"], first.roots)
    assert len(builds) == 2
    LevelPlan.cached(*args)
    assert len(builds) == 2  # stored again: found


def test_an_untangled_plan_beside_other_coats_is_found_in_the_cache_without_growing_them(tmp_path, monkeypatch):
    """A process that finds an untangling coat's plan in the disk cache grows none of the coats it
    yields to; a change to one of those coats builds the plan anew."""
    from pathlib import Path

    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot

    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    wing = Path(__file__).resolve().parents[1] / "jobs" / "wingfold.yaml"
    small = {"render": None, "frames": "1,48", "coats.0.roots": {"count": 120}}
    built = Shot(load_job(wing, small)).plan(0)
    grown = []
    monkeypatch.setattr(Shot, "grow_coat", lambda self, *a, **k: grown.append(a) or pytest.fail("grew a coat"))
    again = Shot(load_job(wing, small)).plan(0)
    assert not grown and np.array_equal(again.roots, built.roots) and np.array_equal(again.height, built.height)
    monkeypatch.undo()
    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    calls = []
    original = Shot.grow_coat
    monkeypatch.setattr(Shot, "grow_coat", lambda self, *a, **k: calls.append(a[0]) or original(self, *a, **k))
    Shot(load_job(wing, {**small, "coats.1.field.n1": 2.5})).plan(0)
    assert calls and set(calls) == {1}  # the flight coat, grown in each pose


def test_a_plan_found_in_the_cache_solves_no_orientation_field(tmp_path, monkeypatch):
    """The key states' orientation fields (a vector heat solve each) are computed only when the
    plan is built: a process that finds it in the disk cache hashes the keys instead; a changed
    key state builds it anew."""
    from pathlib import Path

    from farmcoat.job import load_job
    from farmcoat.pipeline import Shot

    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    demo = Path(__file__).resolve().parents[1] / "jobs" / "demo.yaml"
    small = {"render": None, "coats.0.roots": {"count": 120}, "coats.0.untangle": False}
    built = Shot(load_job(demo, small)).plan(0)
    monkeypatch.setattr(Shot, "_rest_field", lambda *a, **k: pytest.fail("solved an orientation field"))
    again = Shot(load_job(demo, small)).plan(0)
    assert np.array_equal(again.roots, built.roots) and np.array_equal(again.height, built.height)
    assert np.array_equal(again.root_scales, built.root_scales)
    monkeypatch.undo()
    monkeypatch.setenv("FARMCOAT_CACHE", str(tmp_path))
    calls = []
    original = Shot._rest_field
    monkeypatch.setattr(Shot, "_rest_field", lambda self, *a: calls.append(a) or original(self, *a))
    larger = Shot(load_job(demo, {**small, "coats.0.scale": 1.25})).plan(0)
    assert len(calls) == len(built.face)  # one field a key state, for the new plan
    assert larger.root_scales.max() > built.root_scales.max()
