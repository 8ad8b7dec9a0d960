"""The robot specs shipped with wbsafe (one TOML file per robot; see wbsafe.robot_spec)."""
