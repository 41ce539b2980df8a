"""SI annotation: 2 Hz clips, rule meta-actions, the 20-class intent taxonomy, CoT and VQA."""
