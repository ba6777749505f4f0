"""Patient twins: measure a template rig, fit it to a patient's measurements, report how close it came."""
