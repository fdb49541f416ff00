"""The application: scenario files, building and checking a run, the one run pipeline, reproduction and claims."""
