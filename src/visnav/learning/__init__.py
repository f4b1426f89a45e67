"""Online learning (Ch. 5): the memory improves as the robot works."""

from visnav.learning.selective import Decision, LearningConfig, SelectiveLearner

__all__ = ["Decision", "LearningConfig", "SelectiveLearner"]
