"""The Streamlit app: tune the coarse-stage thresholds (and review labels)."""
