"""Soil maps: map_server-style YAML + 8-bit class-id image, class table, lookups (pure numpy)."""
