-- Decision clips of counterfactual pairs whose variants are all indexed: the ego's past is the same, the correct future differs by what the cameras show.
counterfactual_decision AND counterfactual_group IN (
    SELECT counterfactual_group FROM clips
    WHERE counterfactual_decision
    GROUP BY counterfactual_group
    HAVING count(DISTINCT counterfactual_variant) >= 2
)
