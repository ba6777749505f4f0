"""Baking: compensated animation into glTF morph targets (morph.py) or USD point caches (pointcache.py)."""
