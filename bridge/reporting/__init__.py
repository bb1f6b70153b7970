"""Pictures and the inspection report of a session (``gaze-inspect report``).

``load_session(path)`` reads an MCAP recording (``bridge.recording``) or a JSONL gaze session
into ``SessionData``; ``bridge.reporting.figures`` draws the attention timeline, each defect
and the flight with matplotlib (Agg); ``write_report(session, out_dir)`` writes the HTML page
and the Markdown file with the figures.
"""

from bridge.reporting.document import ReportFiles, render_figures, write_report
from bridge.reporting.load import SessionError, attach_truth, load_session
from bridge.reporting.model import SessionData

__all__ = ["ReportFiles", "SessionData", "SessionError", "attach_truth", "load_session", "render_figures", "write_report"]
