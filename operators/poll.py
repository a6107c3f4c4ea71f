"""Shared poll() bodies: whether an operator can run, with the reason shown on its greyed-out button."""


def active_mesh_in_object_mode(cls, context):
    """Operators on the active mesh object that work in Object Mode only."""
    ob = context.active_object
    if ob is None or ob.type != 'MESH':
        cls.poll_message_set("Needs an active mesh object")
        return False
    if context.mode != 'OBJECT':
        cls.poll_message_set("Works in Object Mode")
        return False
    return True


def selected_targets(cls, context, modes, find_targets, mode_message, select_message):
    """Operators on every selected object of a kind (``find_targets(context)`` lists them) that work in
    the given ``modes`` (context.mode values)."""
    if context.mode not in modes:
        cls.poll_message_set(mode_message)
        return False
    if not find_targets(context):
        cls.poll_message_set(select_message)
        return False
    return True
