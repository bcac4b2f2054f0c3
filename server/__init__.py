"""CognitiveReality: server."""
