"""The columns of every export: one per sample field, named and described once."""

# column -> what it is; every exporter names its columns after these (rows.py yields them)
COLUMNS = {
    "row": "the row of the HDF5 file",
    "state_index": "the row of the file's states table the action was applied to",
    "state_id": "the task's id of that state (seeds the state and its hidden cells)",
    "state": "the state the action was applied to (layout: state_layout)",
    "state_image": "that state rendered, RGB",
    "action": "the action, in physical units (action_units)",
    "next_state": "the state after the action, once at rest",
    "next_image": "that state rendered, RGB",
    "component": "dense files only: the cell of the hidden valid set the action lies in",
}
