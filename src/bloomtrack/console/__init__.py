"""The operator console: a web app to plan, run, watch and replay missions (see app.py)."""
