"""A :class:`ClipLabel` as the ``silog_msgs/msg/ClipLabel`` message on ``/label/clip``."""

from __future__ import annotations

import dataclasses

from silog.annotate.label import ClipLabel
from silog.annotate.meta_actions import KinematicFacts
from silog.logformat import ros_builders as ros
from silog.logformat import topics
from silog.logformat.messages import message_class
from silog.logformat.taxonomy import INTENT_INDEX
from silog.logformat.trajectory import STATE_RATE_HZ, ego_trajectory

CLIP_LABEL_TYPE = "silog_msgs/msg/ClipLabel"
NO_FACTS = KinematicFacts(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, None)  # clips without a future


def clip_label_message(label: ClipLabel, t: int) -> object:
    clip, actions, rule = label.clip, label.actions, label.rule
    measured = actions.facts if actions is not None else NO_FACTS
    fields = dataclasses.asdict(measured)
    fields["sustained_yaw"] = fields["sustained_yaw"] or ""
    facts = message_class("silog_msgs/msg/KinematicFacts")(**fields)
    vqa_type = message_class("silog_msgs/msg/VqaPair")
    counterfactual = label.counterfactual
    return message_class(CLIP_LABEL_TYPE)(
        header=ros.header(t, topics.BASE_FRAME),
        sequence_id=clip.sequence_id,
        frame_name=clip.frame_name,
        frame_index=clip.frame_index,
        clip_index=clip.clip_index,
        previous_clip_index=clip.clip_index - 1 if clip.previous_frame_name else -1,
        previous_frame_name=clip.previous_frame_name or "",
        route_command=clip.route_command,
        past=ego_trajectory(clip.past, t, time_offset=-(len(clip.past) - 1) / STATE_RATE_HZ),
        future=ego_trajectory(clip.future, t, time_offset=1.0 / STATE_RATE_HZ),
        has_kinematics=actions is not None,
        lon_action=actions.longitudinal if actions else "",
        lat_action=actions.lateral if actions else "",
        facts=facts,
        intent=label.intent or "",
        intent_index=INTENT_INDEX.get(label.intent or "", -1),
        intent_source=label.annotator
        if label.intent and not label.validator_overrode
        else ("rules" if label.intent else ""),
        rule_intent=rule.intent if rule else "",
        rule_reason=rule.reason if rule else "",
        needs_llm=rule.needs_llm if rule else True,
        validator_overrode=label.validator_overrode,
        proposed_intent=label.proposed_intent or "",
        validator_reason=label.validator_reason or "",
        confidence=label.confidence,
        annotator=label.annotator,
        annotator_version=label.annotator_version,
        cot_perceive=label.cot.perceive,
        cot_predict=label.cot.predict,
        cot_judge=label.cot.judge,
        cot_plan=label.cot.plan,
        cot_text=label.cot_text,
        vqa=[
            vqa_type(category=v.category, question=v.question, answer=v.answer) for v in label.vqa
        ],
        counterfactual_group=counterfactual.group if counterfactual else "",
        counterfactual_variant=counterfactual.variant if counterfactual else "",
        counterfactual_decision=counterfactual.decision if counterfactual else False,
    )
