"""Built-in plugins of mgmpc, registered through the same entry points a third party uses."""
