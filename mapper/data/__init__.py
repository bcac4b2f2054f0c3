"""Package data: bundled synthetic layouts and mapper presets (JSON)."""
