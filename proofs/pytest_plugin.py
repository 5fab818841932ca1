"""pytest plugin of mgmpc (light: imports nothing heavy)."""
