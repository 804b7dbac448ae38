"""Scoring checkpoints on held-out episodes: running an evaluation (:mod:`.run`), its report
(:mod:`.report`) and several side by side (:mod:`.combined`), the paper's metrics (:mod:`.metrics`), the
ReWiND baseline's causal clip predictions (:mod:`.rewind_predict`), predictions written back as MCAP
(:mod:`.prediction_mcap`), the robustness suite (:mod:`.robustness`), figures (:mod:`.plots`) and the
project's results report built from all of them (:mod:`.project_report`).
"""
