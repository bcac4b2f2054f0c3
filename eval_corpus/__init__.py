"""CognitiveReality: eval_corpus."""
