"""CognitiveReality: router."""
