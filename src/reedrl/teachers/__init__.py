"""Teachers label preference queries; synthetic ones follow B-Pref (SPEC.md "Synthetic teachers")."""

from reedrl.teachers.base import Teacher
from reedrl.teachers.synthetic import TEACHER_PRESETS, SyntheticTeacher, TeacherConfig, make_teacher

__all__ = ["TEACHER_PRESETS", "SyntheticTeacher", "Teacher", "TeacherConfig", "make_teacher"]
