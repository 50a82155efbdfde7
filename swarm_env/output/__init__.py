"""What runs write and show: recording and metrics, plots, frames and videos (no engine)."""
