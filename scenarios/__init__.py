"""The scenarios shipped with wbsafe: scenario files (TOML, see wbsafe.scenario) and runnable scripts
of the public API (run each as a script: ``python scenarios/own_urdf.py``)."""
