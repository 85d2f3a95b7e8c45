"""eval/attribution.py: a wrong first frame named the search's or the objective's failure."""
import numpy as np

from smd_handcap.eval.attribution import TIE, WRONG_MM, first_frame, verdict
from smd_handcap.model import kinematics
from smd_handcap.track.settings import TrackerSettings


def test_a_found_hand_is_right_and_its_true_pose_scores_near_it(frame):
    model, intr, p, depth = frame
    out = first_frame(depth, intr, model, kinematics.keypoints(model, p))
    assert out["verdict"] == "right"
    assert out["searched"][0] < WRONG_MM
    assert out["true"][0] < 1.0                       # the built-in hand poses its own keypoints
    # the true pose, solved, scores within a factor of the searched one (both fit the frame)
    assert out["true_solved"][1] < 2 * out["searched"][1]


def test_a_claimed_pose_off_the_hand_makes_the_found_one_the_objective_s_choice(frame):
    """Keypoints 6 cm beside the rendered hand: the search finds the hand (wrong against them)
    and it scores better than any pose at the keypoints: the objective's preference."""
    model, intr, p, depth = frame
    q = p.copy()
    q[0] += 0.06
    out = first_frame(depth, intr, model, kinematics.keypoints(model, q))
    assert out["searched"][0] > WRONG_MM
    assert out["searched"][1] < out["true"][1]
    assert out["verdict"] == "objective"


def test_a_search_too_short_to_find_the_hand_is_the_search_s_failure(frame):
    model, intr, p, depth = frame
    # steps of 0.01 mm and 0.01 deg: the search stays at its open-hand guesses
    short = TrackerSettings().changed(solve__max_step=0.01, solve__polish_steps=0)
    out = first_frame(depth, intr, model, kinematics.keypoints(model, p), short, wrong_mm=10.0)
    assert out["searched"][0] > 10.0
    assert out["true_solved"][0] < 10.0
    assert out["verdict"] == "search"


def test_the_verdict_counts_the_solved_pose_only_near_the_truth_and_calls_near_scores_a_tie():
    wrong = (50.0, 1.0)
    assert verdict((10.0, 9.0), (5.0, 1.0), (5.0, 1.0)) == "right"
    assert verdict(wrong, (5.0, 2.0), (8.0, 0.5)) == "search"          # the solved pose wins
    assert verdict(wrong, (5.0, 2.0), (45.0, 0.5)) == "objective"      # ... but it left the truth
    assert verdict(wrong, (5.0, 1.0 + TIE / 2), (8.0, 3.0)) == "tie"
    assert verdict(wrong, (5.0, 1.0 - 2 * TIE), (8.0, 3.0)) == "search"


def test_an_empty_frame_has_no_searched_pose_and_tells_nothing(frame):
    """No depth at all: the search finds nothing (no pose to score, not the zero pose's
    keypoints), and no pose scores on it either: a tie."""
    model, intr, p, depth = frame
    out = first_frame(np.zeros_like(depth), intr, model, kinematics.keypoints(model, p))
    assert np.isnan(out["searched"][0]) and out["searched"][1] == np.inf
    assert out["true"][1] == np.inf
    assert out["verdict"] == "tie"
