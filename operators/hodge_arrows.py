"""The "DEC Arrows" Geometry Nodes modifier: a vector attribute drawn as instanced arrows.

Built in code, once per .blend: the node group "DEC Arrows" (marked with the custom property
``ARROWS_MARKER`` = ``ARROWS_VERSION``, so a user's own group of that name is never taken over) and
the material "DEC Arrows" are created on first use and reused afterwards; every object that shows
arrows has one modifier "DEC Arrows" that uses the group. The group, in words:

    mesh -> points (the vertices, or the face centres when "Face Centres" is on)
         -> keep a random "Fraction" of them
         -> v = Named Attribute(the "Attribute" input, a vector), m = |v| / reference
            (reference = the "Reference Magnitude" input, or the largest |v| when it is 0)
         -> store the colour ramp of m as the FLOAT_COLOR point attribute ``COLOR_ATTRIBUTE``
         -> Instance on Points: an arrow mesh (shaft + cone, length 1 along +Z, base at the point)
            rotated by Align Rotation to Vector (Z to v) and scaled by m x "Scale"
         -> optionally Realize Instances, then joined with the input mesh.

Switching the drawn component is one field of the modifier panel: the "Attribute" string
(``dec_exact``, ``dec_coexact``, ``dec_harmonic``, ``dec_field`` or any vector attribute). The
material colours the arrows by the stored colour, both as instances (Attribute node, Instancer) and
realized (Attribute node, Geometry), so Cycles and EEVEE renders show the magnitude.
"""

import bpy

GROUP_NAME = "DEC Arrows"
MODIFIER_NAME = "DEC Arrows"
MATERIAL_NAME = "DEC Arrows"
COLOR_ATTRIBUTE = "dec_arrow_color"

#: Custom property on the node group / material that marks them as built by this module; a group
#: or material with another (older) version is left alone and a new one is built beside it.
ARROWS_MARKER = "dec_arrows_version"
ARROWS_VERSION = 1

#: (name, socket type, default, min, max, description) of the modifier inputs, in panel order.
INPUTS = (
    ("Attribute", 'NodeSocketString', "dec_coexact", None, None,
     "Vector attribute drawn as arrows (dec_field, dec_exact, dec_coexact, dec_harmonic, ...)"),
    ("Face Centres", 'NodeSocketBool', False, None, None,
     "Put the arrows on the face centres (for face-domain attributes) instead of the vertices"),
    ("Scale", 'NodeSocketFloat', 0.1, 0.0, 1e6,
     "Length of an arrow whose vector has the reference magnitude (object units)"),
    ("Reference Magnitude", 'NodeSocketFloat', 0.0, 0.0, 1e30,
     "Vector length drawn at full Scale and full colour; 0 uses the largest length of the attribute"),
    ("Thickness", 'NodeSocketFloat', 1.0, 0.0, 100.0, "Arrow thickness relative to the default"),
    ("Fraction", 'NodeSocketFloat', 1.0, 0.0, 1.0, "Share of the points that get an arrow (random)"),
    ("Seed", 'NodeSocketInt', 0, None, None, "Seed of the random choice of points"),
    ("Realize", 'NodeSocketBool', False, None, None,
     "Realize the arrows into mesh geometry (needed for exporters; instances are lighter)"),
)

#: Colour ramp stops (position, linear RGBA) from small to large magnitude (viridis-like).
RAMP = ((0.0, (0.05, 0.01, 0.15, 1.0)), (0.25, (0.05, 0.10, 0.35, 1.0)), (0.5, (0.02, 0.35, 0.30, 1.0)),
        (0.75, (0.30, 0.65, 0.08, 1.0)), (1.0, (0.98, 0.80, 0.02, 1.0)))


def _ours(idblock):
    return idblock is not None and idblock.get(ARROWS_MARKER) == ARROWS_VERSION


def ensure_material():
    """The "DEC Arrows" material (built once): base colour from ``COLOR_ATTRIBUTE``."""
    mat = next((m for m in bpy.data.materials if m.name.startswith(MATERIAL_NAME) and _ours(m)), None)
    if mat is not None:
        return mat
    mat = bpy.data.materials.new(MATERIAL_NAME)
    try:
        _fill_material(mat)
    except BaseException:               # never leave a half-built material behind (it would not be reused)
        bpy.data.materials.remove(mat)
        raise
    mat[ARROWS_MARKER] = ARROWS_VERSION  # marked only once complete: a marked material is reused as is
    return mat


def _fill_material(mat):
    if mat.node_tree is None:               # Blender < 5.0; 5.0 gives new materials nodes (use_nodes is deprecated)
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type == 'BSDF_PRINCIPLED')
    bsdf.inputs["Roughness"].default_value = 0.45
    # instanced arrows carry the colour as an instance attribute, realized ones as a point attribute:
    # each lookup gives 0 where the attribute is missing, so their sum is the colour in both cases
    geo, inst = nodes.new('ShaderNodeAttribute'), nodes.new('ShaderNodeAttribute')
    geo.attribute_type, inst.attribute_type = 'GEOMETRY', 'INSTANCER'
    geo.attribute_name = inst.attribute_name = COLOR_ATTRIBUTE
    geo.location, inst.location = (-600, 300), (-600, 0)
    add = nodes.new('ShaderNodeMix')
    add.data_type, add.blend_type, add.location = 'RGBA', 'ADD', (-300, 200)
    add.inputs[0].default_value = 1.0
    links.new(geo.outputs["Color"], add.inputs[6])
    links.new(inst.outputs["Color"], add.inputs[7])
    links.new(add.outputs[2], bsdf.inputs["Base Color"])
    mat.diffuse_color = RAMP[-1][1]


def _socket(node, name, kind=None, out=False):
    """The first enabled socket called ``name`` (optionally of type ``kind``): several nodes have
    duplicate names (Vector Math, Random Value) and only one of them is active."""
    sockets = node.outputs if out else node.inputs
    for s in sockets:
        if s.name == name and (kind is None or s.type == kind) and getattr(s, "enabled", True):
            return s
    for s in sockets:
        if s.name == name and (kind is None or s.type == kind):
            return s
    raise KeyError(f"{node.bl_idname} has no {'output' if out else 'input'} {name!r} ({kind})")


def _build_group():
    """A new, complete "DEC Arrows" group. It is marked as ours only once every node is in place, and
    removed when building fails (a Blender whose nodes differ): a marked group is reused as it is, so
    a half-built one would otherwise draw nothing in every later run and every saved file."""
    ng = bpy.data.node_groups.new(GROUP_NAME, 'GeometryNodeTree')
    try:
        _fill_group(ng)
    except BaseException:
        bpy.data.node_groups.remove(ng)
        raise
    ng[ARROWS_MARKER] = ARROWS_VERSION
    return ng


def _fill_group(ng):
    ng.description = "Draws a vector attribute as arrows coloured by magnitude (DEC Polygon Tools)"
    iface = ng.interface
    iface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    for name, kind, default, lo, hi, tip in INPUTS:
        s = iface.new_socket(name, in_out='INPUT', socket_type=kind)
        s.default_value = default
        s.description = tip
        if lo is not None:
            s.min_value, s.max_value = lo, hi
    iface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')

    N, L = ng.nodes, ng.links
    x = [0]

    def node(kind, **props):
        n = N.new(kind)
        for k, v in props.items():
            setattr(n, k, v)
        n.location = (x[0], 0)
        x[0] += 200
        return n

    gin, gout = node('NodeGroupInput'), N.new('NodeGroupOutput')
    inp = {s.name: s for s in gin.outputs}

    # points: vertices or face centres (face attributes move with them to the points)
    on_verts = node('GeometryNodeMeshToPoints', mode='VERTICES')
    on_faces = node('GeometryNodeMeshToPoints', mode='FACES')
    L.new(inp["Geometry"], on_verts.inputs["Mesh"])
    L.new(inp["Geometry"], on_faces.inputs["Mesh"])
    pick = node('GeometryNodeSwitch', input_type='GEOMETRY')
    L.new(inp["Face Centres"], pick.inputs["Switch"])
    L.new(on_verts.outputs["Points"], pick.inputs["False"])
    L.new(on_faces.outputs["Points"], pick.inputs["True"])

    # the vector and its length relative to the reference
    vec = node('GeometryNodeInputNamedAttribute', data_type='FLOAT_VECTOR')
    L.new(inp["Attribute"], vec.inputs["Name"])
    length = node('ShaderNodeVectorMath', operation='LENGTH')
    L.new(_socket(vec, "Attribute", 'VECTOR', out=True), length.inputs[0])
    stat = node('GeometryNodeAttributeStatistic', data_type='FLOAT', domain='POINT')
    L.new(pick.outputs["Output"], stat.inputs["Geometry"])
    L.new(_socket(length, "Value", out=True), _socket(stat, "Attribute", 'VALUE'))
    use_max = node('ShaderNodeMath', operation='COMPARE')        # reference == 0 -> the largest |v|
    L.new(inp["Reference Magnitude"], use_max.inputs[0])
    use_max.inputs[1].default_value, use_max.inputs[2].default_value = 0.0, 0.0
    ref = node('ShaderNodeMix', data_type='FLOAT')
    L.new(use_max.outputs[0], ref.inputs[0])
    L.new(inp["Reference Magnitude"], _socket(ref, "A", 'VALUE'))
    L.new(_socket(stat, "Max", out=True), _socket(ref, "B", 'VALUE'))
    rel = node('ShaderNodeMath', operation='DIVIDE')             # 0 / 0 is 0 in geometry nodes
    L.new(_socket(length, "Value", out=True), rel.inputs[0])
    L.new(_socket(ref, "Result", 'VALUE', out=True), rel.inputs[1])

    # colour by magnitude, stored on the points (it moves on to the instances)
    ramp = node('ShaderNodeValToRGB')
    elements = ramp.color_ramp.elements
    while len(elements) < len(RAMP):
        elements.new(0.5)
    for e, (pos, rgba) in zip(elements, RAMP):
        e.position, e.color = pos, rgba
    clamp = node('ShaderNodeClamp')
    L.new(rel.outputs[0], clamp.inputs["Value"])
    L.new(clamp.outputs[0], ramp.inputs["Fac"] if "Fac" in ramp.inputs else ramp.inputs[0])
    store = node('GeometryNodeStoreNamedAttribute', data_type='FLOAT_COLOR', domain='POINT')
    store.inputs["Name"].default_value = COLOR_ATTRIBUTE
    L.new(pick.outputs["Output"], store.inputs["Geometry"])
    L.new(ramp.outputs["Color"], _socket(store, "Value", 'RGBA'))

    # the arrow: a shaft and a cone head, length 1 along +Z, base at the origin
    shaft = node('GeometryNodeMeshCylinder')
    shaft.inputs["Vertices"].default_value = 8
    shaft.inputs["Depth"].default_value = 0.7
    head = node('GeometryNodeMeshCone')
    head.inputs["Vertices"].default_value = 12
    head.inputs["Radius Top"].default_value = 0.0
    head.inputs["Depth"].default_value = 0.3
    width = node('ShaderNodeMath', operation='MULTIPLY')
    L.new(inp["Thickness"], width.inputs[0])
    width.inputs[1].default_value = 0.05
    L.new(width.outputs[0], shaft.inputs["Radius"])
    head_width = node('ShaderNodeMath', operation='MULTIPLY')
    L.new(inp["Thickness"], head_width.inputs[0])
    head_width.inputs[1].default_value = 0.14
    L.new(head_width.outputs[0], head.inputs["Radius Bottom"])
    move_shaft = node('GeometryNodeTransform')
    move_shaft.inputs["Translation"].default_value = (0.0, 0.0, 0.35)
    move_head = node('GeometryNodeTransform')
    move_head.inputs["Translation"].default_value = (0.0, 0.0, 0.85)
    L.new(shaft.outputs["Mesh"], move_shaft.inputs["Geometry"])
    L.new(head.outputs["Mesh"], move_head.inputs["Geometry"])
    arrow = node('GeometryNodeJoinGeometry')
    L.new(move_head.outputs["Geometry"], arrow.inputs["Geometry"])
    L.new(move_shaft.outputs["Geometry"], arrow.inputs["Geometry"])
    smooth = node('GeometryNodeSetShadeSmooth')
    L.new(arrow.outputs["Geometry"], smooth.inputs[0])
    material = node('GeometryNodeSetMaterial')
    material.inputs["Material"].default_value = ensure_material()
    L.new(smooth.outputs[0], material.inputs["Geometry"])

    # instance: Z along v, scaled by |v| / reference x Scale; a random Fraction of the points
    align = node('FunctionNodeAlignRotationToVector', axis='Z')
    L.new(_socket(vec, "Attribute", 'VECTOR', out=True), align.inputs["Vector"])
    size = node('ShaderNodeMath', operation='MULTIPLY')
    L.new(rel.outputs[0], size.inputs[0])
    L.new(inp["Scale"], size.inputs[1])
    keep = node('FunctionNodeRandomValue', data_type='BOOLEAN')
    L.new(inp["Fraction"], _socket(keep, "Probability"))
    L.new(inp["Seed"], _socket(keep, "Seed"))
    nonzero = node('ShaderNodeMath', operation='GREATER_THAN')
    L.new(_socket(length, "Value", out=True), nonzero.inputs[0])
    nonzero.inputs[1].default_value = 0.0
    both = node('FunctionNodeBooleanMath', operation='AND')
    L.new(_socket(keep, "Value", 'BOOLEAN', out=True), both.inputs[0])
    L.new(nonzero.outputs[0], both.inputs[1])
    place = node('GeometryNodeInstanceOnPoints')
    L.new(store.outputs["Geometry"], place.inputs["Points"])
    L.new(both.outputs[0], place.inputs["Selection"])
    L.new(material.outputs["Geometry"], place.inputs["Instance"])
    L.new(align.outputs["Rotation"], place.inputs["Rotation"])
    L.new(size.outputs[0], place.inputs["Scale"])
    realize = node('GeometryNodeRealizeInstances')
    L.new(place.outputs["Instances"], realize.inputs["Geometry"])
    maybe = node('GeometryNodeSwitch', input_type='GEOMETRY')
    L.new(inp["Realize"], maybe.inputs["Switch"])
    L.new(place.outputs["Instances"], maybe.inputs["False"])
    L.new(realize.outputs["Geometry"], maybe.inputs["True"])
    join = node('GeometryNodeJoinGeometry')
    L.new(maybe.outputs["Output"], join.inputs["Geometry"])
    L.new(inp["Geometry"], join.inputs["Geometry"])
    L.new(join.outputs["Geometry"], gout.inputs[0])
    gout.location = (x[0], 0)


def ensure_node_group():
    """The "DEC Arrows" node group of this .blend, built on first use and reused afterwards."""
    ng = next((g for g in bpy.data.node_groups
               if g.bl_idname == 'GeometryNodeTree' and g.name.startswith(GROUP_NAME) and _ours(g)), None)
    return ng if ng is not None else _build_group()


def input_identifiers(ng):
    """{input name: socket identifier} of the group; modifier inputs are keyed by identifier."""
    return {item.name: item.identifier for item in ng.interface.items_tree
            if item.item_type == 'SOCKET' and item.in_out == 'INPUT'}


def ensure_modifier(ob, **values):
    """Add (or update) the "DEC Arrows" modifier of ``ob``, last in the stack, and set its inputs by
    name (``Attribute="dec_coexact"``, ``Scale=0.2``, ...). Returns the modifier."""
    ng = ensure_node_group()
    mod = ob.modifiers.get(MODIFIER_NAME)
    if mod is not None and mod.type != 'NODES':
        raise RuntimeError(f"{ob.name}: a modifier named {MODIFIER_NAME!r} exists and is not a "
                           f"Geometry Nodes modifier; rename it")
    if mod is None:
        mod = ob.modifiers.new(MODIFIER_NAME, 'NODES')
    last = len(ob.modifiers) - 1
    index = list(ob.modifiers).index(mod)
    if index != last:
        ob.modifiers.move(index, last)          # the arrows go on what the other modifiers made
    if mod.node_group != ng:
        mod.node_group = ng
    ids = input_identifiers(ng)
    for name, value in values.items():
        mod[ids[name]] = value
    ob.update_tag()
    return mod


def modifier_inputs(mod):
    """{input name: value} of a "DEC Arrows" modifier (for tests and scripts)."""
    return {name: mod[ident] for name, ident in input_identifiers(mod.node_group).items() if ident in mod}
