"""The studies on the simulated world: traversability (reproduce), localization (study, sweep, figures) and soil evidence."""
