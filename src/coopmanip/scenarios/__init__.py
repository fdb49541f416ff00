"""Built-in scenario files (TOML). Listed by `coopmanip list`."""
