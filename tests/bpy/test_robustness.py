"""Issue 7: DEC Smooth on the bad-input corpus (tests/bpy/corpus.py).

For every case: build the scene, snapshot every object (all mesh attributes including topology,
UV maps, shape keys, vertex groups, materials; modifiers, transform, selection, mode), run
``bpy.ops.mesh.dec_smooth``, and check

* the documented outcome (worked / ERROR / nothing to do / poll) and its message,
* no traceback anywhere and no NaN written,
* nothing lost: a refused case leaves every snapshot identical; a case that worked changes only
  what it is meant to (the positions, or the active shape key, or adds the new shape key),
* the case's property (``check``), and for ``fix`` cases that the fix the message suggests works.

With DEC_ROBUSTNESS_LOG set, every outcome is logged for tools/robustness_report.py, which
writes docs/robustness.md from it.
"""
import importlib
import re
import time
from types import SimpleNamespace

import numpy as np
import pytest

import corpus
import robustness_log
from corpus import CASES, ERROR, NOTHING, POLL, WORKED


@pytest.fixture(scope="module")
def env(addon):
    import bpy

    def module(name):
        return importlib.import_module(f"{addon.__name__}.{name}")

    return SimpleNamespace(bpy=bpy, bm=module("operators.blender_mesh"), core=module("dec"),
                           smooth=module("operators.smooth"))


def reset(bpy):
    if bpy.context.object is not None and bpy.context.object.mode != 'OBJECT':
        bpy.ops.object.mode_set(mode='OBJECT')
    bpy.ops.wm.read_homefile(use_empty=True)


# ---------------------------------------------------------------------------------------- snapshots

def _rna_values(struct):
    """Every plain (non-pointer, non-collection) RNA property of ``struct``: name -> value."""
    values = {}
    for prop in struct.bl_rna.properties:
        if prop.identifier == "rna_type" or prop.type in {'POINTER', 'COLLECTION'}:
            continue
        value = getattr(struct, prop.identifier)
        if getattr(prop, "is_array", False) or prop.type == 'ENUM' and prop.is_enum_flag:
            value = tuple(value)
        values[prop.identifier] = value
    return values


def object_snapshot(ob):
    """What the operator must not change on the object itself (its data has mesh_snapshot)."""
    snap = {
        "type": ob.type,
        "data": ob.data.name if ob.data is not None else None,
        "matrix_world": tuple(tuple(row) for row in ob.matrix_world),
        "modifiers": [_rna_values(md) for md in ob.modifiers],
        "vertex_groups": [group.name for group in ob.vertex_groups],
        "active_shape_key_index": ob.active_shape_key_index,
        "selected": ob.select_get(),
        "mode": ob.mode,
    }
    if ob.type == 'CURVE':
        snap["points"] = [tuple(tuple(p.co) for p in (spline.bezier_points if spline.type == 'BEZIER'
                                                      else spline.points)) for spline in ob.data.splines]
    return snap


def scene_snapshot(env):
    bpy = env.bpy
    return {ob.name: (object_snapshot(ob), env.bm.mesh_snapshot(ob) if ob.type == 'MESH' else None)
            for ob in bpy.data.objects}


def compare(env, before, after, s, worked):
    """Differences not allowed by the outcome: none when refused; for a case that worked, only what
    ``s.allow`` (default: the "position" attribute) permits on the smoothed objects."""
    assert before.keys() == after.keys(), (sorted(before), sorted(after))
    smoothed = {ob.name for ob in s.smoothed} if worked else set()
    diffs = []
    for name in before:
        (ob_before, mesh_before), (ob_after, mesh_after) = before[name], after[name]
        allow = s.allow.get(name, dict(ignore_attributes={"position"})) if name in smoothed else {}
        if mesh_before is not None:
            diffs += [f"{name}: {d}" for d in env.bm.snapshot_diff(mesh_before, mesh_after, **allow)]
        skip = {"active_shape_key_index"} if allow.get("ignore_new_shape_keys") else set()
        diffs += [f"{name}: object {key}" for key in ob_before
                  if key not in skip and ob_before[key] != ob_after[key]]
    return diffs


def what_may_change(s, worked):
    if not worked or not s.smoothed:
        return "nothing"
    allow = s.allow.get(s.smoothed[0].name, {})
    if allow.get("ignore_new_shape_keys"):
        return "a new shape key"
    if allow.get("ignore_shape_keys"):
        return "shape key " + ", ".join(sorted(allow["ignore_shape_keys"]))
    return "positions"


# ---------------------------------------------------------------------------------------- driver

def run_operator(env, idname, props):
    """(outcome, message or None, seconds) of one operator call, e.g. bpy.ops.mesh.dec_smooth."""
    module, name = idname.split(".")
    operator = getattr(getattr(env.bpy.ops, module), name)
    start = time.perf_counter()
    try:
        result = operator(**props)
    except RuntimeError as exc:
        text = str(exc).strip()
        outcome = POLL if "poll()" in text else ERROR
        return outcome, re.sub(r"^Error: ", "", text), time.perf_counter() - start
    outcome = WORKED if result == {'FINISHED'} else NOTHING
    return outcome, None, time.perf_counter() - start


def console_lines(text, kind):
    return [line[len(kind) + 2:].strip() for line in text.splitlines() if line.startswith(kind + ": ")]


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case(env, case, capfd, monkeypatch):
    row = dict(case=case.name, input=case.input, expected=case.expect, note=case.note)
    if case.requires is not None and not case.requires.exists():
        robustness_log.record("operator", **row, outcome="skipped",
                              message=f"{case.requires.name} not present in ../shared/meshes")
        pytest.skip(f"{case.requires} not present")
    bpy = env.bpy
    reset(bpy)
    s = case.build(env)
    if s.edit_mode:                       # baseline after one Edit Mode round trip (Blender's own
        corpus.select_only(env, *s.edit_mode)   # conversion adds/drops internal layers)
        bpy.ops.object.mode_set(mode='EDIT')
        bpy.ops.object.mode_set(mode='OBJECT')
    before = scene_snapshot(env)
    s.before_positions = {ob.name: env.bm.read_positions(ob.data) for ob in bpy.data.objects
                          if ob.type == 'MESH'}
    selection = [ob for ob in bpy.context.view_layer.objects if ob.select_get()]
    active = bpy.context.view_layer.objects.active
    if s.edit_mode:
        corpus.select_only(env, *s.edit_mode)
        bpy.ops.object.mode_set(mode='EDIT')
        for ob in bpy.context.view_layer.objects:
            ob.select_set(ob in selection)
        bpy.context.view_layer.objects.active = active
    for target, name, value in s.patches:
        monkeypatch.setattr(target, name, value)
    capfd.readouterr()

    outcome, error, s.seconds = run_operator(env, case.operator, case.props)

    console = capfd.readouterr()
    s.reports = console.out + console.err
    monkeypatch.undo()
    if s.edit_mode:
        assert all(ob.mode == 'EDIT' for ob in s.edit_mode), "Edit Mode not restored"
        bpy.ops.object.mode_set(mode='OBJECT')
    after = scene_snapshot(env)
    warnings = console_lines(s.reports, "Warning")
    message = error or "; ".join(warnings + console_lines(s.reports, "Info"))
    row.update(outcome=outcome, message=message, seconds=round(s.seconds, 3))

    assert "Traceback" not in s.reports, s.reports
    assert outcome == case.expect, f"expected {case.expect}, got {outcome}: {message}"
    if case.message:
        searched = error if outcome in (ERROR, POLL) else "\n".join(warnings)
        s.match = re.search(case.message, searched or "")
        assert s.match, f"{case.message!r} not in {searched!r}"
    for name, p in s.before_positions.items():
        if np.isfinite(p).all():
            assert np.isfinite(env.bm.read_positions(bpy.data.objects[name].data)).all(), f"{name}: NaN written"
    diffs = compare(env, before, after, s, outcome == WORKED)
    changed = bool(compare(env, before, after, s, False))    # anything at all, allowed or not
    row.update(data_unchanged=not diffs,
               may_change=what_may_change(s, outcome == WORKED) if changed else "nothing")
    assert diffs == [], diffs
    if case.check is not None:
        row["property"] = case.check(env, s)
    if case.fix is not None:
        verdict = case.fix(env, s)
        if verdict is None:           # a repair: now the operator must work
            assert run_operator(env, case.operator, case.props)[0] == WORKED
        row["fix"] = case.fix.__doc__.strip()
    robustness_log.record("operator", **row)


def test_corpus_covers_the_issue():
    """Every generated case issue 7 lists is in the corpus (names as in the issue)."""
    names = " | ".join(c.name for c in CASES)
    for wanted in ("empty mesh", "single face", "isolated vertices", "loose edges", "repeated vertex",
                   "duplicate faces", "flipped face", "zero-area", "collinear", "coincident vertices",
                   "NaN", "inf", "1e-8 scale", "1e8 scale", "1-face-wide strip", "every vertex on the boundary",
                   "every vertex pinned", "Time Step 0", "Time Step 1e9", "Iterations 0", "Iterations 10^4",
                   "non-mesh", "nothing selected", "Edit Mode, nothing selected", "two objects, one mesh",
                   "modifiers", "shape keys", "catmark_fan.obj", "moebius.obj", "catmark_nonquads.obj",
                   "suzanne.obj", "bilinear_nonplanar.obj", "stanford-bunny.obj", "solver"):
        assert wanted in names, wanted
    assert len({c.name for c in CASES}) == len(CASES)
