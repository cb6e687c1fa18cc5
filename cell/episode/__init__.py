"""The physical episode: its state and per-item step (`core`), senses, pick and place sides, judges, records, and the env.

    core.py       Episode: the cell, the policy, the log; `item_steps`, one item; `steps`, the episode
    sensing.py    the looks (each bin, after the lift) and the station's measurement and check
    picking.py    `pick_and_measure`: candidate faces in tier order, one retry policy, put-backs
    placing.py    the policy's plan on the measured map, the cell's vetoes, the placement and its replans
    judge.py      each placement and its neighbours judged on the truth, lost boxes, the execution metrics
    recording.py  each item's record and the episode's
    env.py        `PickAndPackEnv` (gopt_cell/PickAndPack-v0) and `run_episode`, the one loop driving it

A step that asks the policy is a generator (`placing.Decisions`): it yields each observation and
is sent the action; `placing.answered` answers them with a policy's `select`.
"""

from cell.episode.core import NOISE_STREAM, Episode, check_episode_inputs, video_file
from cell.episode.env import ENV_ID, EpisodeWithVideo, PickAndPackEnv, run_episode
from cell.episode.picking import LEAVE_FACE, PICK_ATTEMPTS, RETRY_DISTANCE_M, Picked
from cell.episode.placing import Choice, Placed, Plan, answered
from cell.episode.recording import MAX_DETAIL, NORMAL_ENDS, heightmap_errors, mm
from cell.episode.sensing import BinView
from cell.episode_config import to_cells
from cell.video import VideoOutput

__all__ = ["BinView", "Choice", "ENV_ID", "Episode", "EpisodeWithVideo", "LEAVE_FACE", "MAX_DETAIL", "NOISE_STREAM",
           "NORMAL_ENDS", "PICK_ATTEMPTS", "Picked", "PickAndPackEnv", "Placed", "Plan", "RETRY_DISTANCE_M",
           "VideoOutput", "answered", "check_episode_inputs", "heightmap_errors", "mm", "run_episode", "to_cells",
           "video_file"]
