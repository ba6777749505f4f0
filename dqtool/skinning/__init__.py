"""Skinning methods (lbs, dqs, dqs-bc), joint radii and the pipeline that feeds them from an Asset."""
