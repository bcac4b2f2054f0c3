"""CognitiveReality: sandbox."""
