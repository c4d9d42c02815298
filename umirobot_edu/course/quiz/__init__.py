"""The weekly quizzes: the Markdown format, student files, grading and LMS exports."""
