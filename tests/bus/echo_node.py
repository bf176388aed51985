"""A node for the two-process tests: echoes images and joint states back, and answers a query."""
from __future__ import annotations

from bus import topics
from bus.messages import ArmGoalResult, JointState, RawImage
from bus.node import Node
from bus.session import BusConfig


class EchoNode(Node):
    """Listens as the hub; re-publishes every left image on the right-image topic, every joint state (seq + 1)
    on the joint-state topic of robot "echo", and answers arm/goal."""

    def setup(self) -> None:
        self.image_out = self.publisher(topics.CAMERA_RIGHT_IMAGE)
        self.joint_out = self.publisher(topics.ARM_JOINT_STATE, robot="echo")
        self.subscribe(topics.CAMERA_LEFT_IMAGE, self.on_image, newest_only=False)
        self.subscribe(topics.ARM_JOINT_STATE, self.on_joints)
        self.serve(topics.ARM_GOAL, lambda goal: ArmGoalResult(goal_id=goal.goal_id, ok=True, message="echo"))

    def on_image(self, img: RawImage) -> None:
        self.image_out.put(img)

    def on_joints(self, js: JointState) -> None:
        js.seq += 1
        self.joint_out.put(js)


def make_echo(hub: str) -> EchoNode:
    return EchoNode("echo", BusConfig(robot="test", hub=hub), role="hub")
