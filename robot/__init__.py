"""The robots: task-selection policies (pure numpy) and the thin Zenoh node that runs one."""
