"""CognitiveReality: tools."""
