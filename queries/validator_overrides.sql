-- Clips whose annotator's intent contradicted the meta-actions and was replaced by the rule fallback.
validator_overrode
