"""Package data of the simulator (the default scenario TOML)."""
