"""CognitiveReality: mapper."""
