"""The built-in mission files (TOML), loaded by ``slungload.mission.load_mission``."""
