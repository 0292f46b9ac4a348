"""The claims of the three papers that "What reproduces" judges (experiments/verdicts.py), each read from
the results of the paper's protocol: the experiment named in each comparison."""

from __future__ import annotations

import dataclasses

from experiments.verdicts import Claim, Comparison, Reading

# the results file each paper table is judged on: its paper-protocol run
TAM_TABLE3 = "tam_table3"
TAM_TABLE5 = "tam_table5_oda"
TAM_TABLE6 = "tam_table6_state"
TAM_TABLE7 = "tam_table7_fig8"
TAM_FIG7 = "tam_fig7"
HISTORY_TABLE1 = "history_table1"
HISTORY_TABLE2 = "history_table2"
HISTORY_FIG3 = "history_fig3"
GERMS_FIG7 = "germs_fig7_paper"
GERMS_TABLE2 = "germs_table2_paper"
GERMS_GAME_LENGTHS = {10: "germs_fig7_game10", 20: "germs_fig7_game20"}   # germs_fig7_paper at other lengths
# the named variant of each (its settings not in the paper, labelled in its config's [departures])
VARIANTS = {TAM_TABLE3: "tam_table3_variant", TAM_TABLE5: "tam_table5_oda_variant",
            TAM_TABLE6: "tam_table6_state_variant", TAM_TABLE7: "tam_table7_fig8_variant",
            TAM_FIG7: "tam_fig7_variant", HISTORY_TABLE1: "history_table1_variant",
            HISTORY_TABLE2: "history_table2_variant", HISTORY_FIG3: "history_fig3_variant",
            GERMS_FIG7: "germs_fig7", GERMS_TABLE2: "germs_table2"}
# the floor of each variant matched to its test rule, where the paper's floor has one: Random_unvisited
# for argmax_unvisited, Random-new (uniform over the rotations to a frame not fused yet) for revisits masked
MATCHED_FLOORS = {**{variant: {"Random": "Random_unvisited"} for variant in
                     ("history_table1_variant", "history_table2_variant", "history_fig3_variant")},
                  **{variant: {"Random": "Random-new"} for variant in ("germs_fig7", "germs_table2")}}
GERMS_HORIZON = 30   # test moves of Fig. 7 and Table 2; a level not reached within them counts as 31
TAM_EVERY = 465      # Table 7 and Fig. 8 test every 465 learning steps (D3.11)
# Margins of the claims that are not "A beats B" (docs/decisions.md D6): "a high score" is a final score
# within SCORE_MARGIN of RM's (the spread of Table II's published scores, 0.9278-0.9350); "no significant
# difference" between game-play lengths is an accuracy difference within ACCURACY_MARGIN.
SCORE_MARGIN, ACCURACY_MARGIN = 0.01, 0.02

SR_AVERAGE = {"scan": "average", "budget": 100}
# D3.5: "TAM" is the per_state action memory; TAM_literal is Algorithm 1 as printed
PER_STATE = "TAM = the per_state action memory"
LITERAL = "TAM_literal: Algorithm 1 as printed"


def _versus(experiment, metric, method, others, direction, where=None, **extra):
    return tuple(Comparison(experiment, metric, (method, {}), (other, {}), direction, dict(where or {}), **extra)
                 for other in others)


def _both_arms(experiment, metric, a, b, direction, where, **extra):
    return tuple(Comparison(experiment, metric, (a, {}), (b, {}), direction, {"arm": arm, **where}, **extra)
                 for arm in ("left", "right"))


def _as_printed(comparisons):
    """D3.5: the same comparisons with TAM read as Algorithm 1 prints it (TAM_literal)."""
    literal = lambda side: ("TAM_literal", side[1]) if side[0] == "TAM" else side  # noqa: E731
    return Reading("D3.5", PER_STATE, LITERAL,
                   tuple(dataclasses.replace(c, a=literal(c.a), b=literal(c.b)) for c in comparisons), printed=True)


def _tam_claim(key, source, statement, comparisons):
    """A claim about TAM's action memory: judged under D3.5's per_state reading and as printed."""
    return Claim(key, "TAM", source, statement, comparisons, reading=_as_printed(comparisons))


CLAIMS = (
    # ---------------------------------------------------------------------------------------- TAM
    _tam_claim("tam_sr_beats_dqn_family", "Table 3; Sec. 4.2, conclusion 1",
               "TAM has the highest SR of the DQN-based methods (0.79 against 0.46-0.62)",
               _versus(TAM_TABLE3, "SR", "TAM", ("DQN", "DDQN", "D3QN", "DQN_dueling"), +1, SR_AVERAGE)),
    _tam_claim("tam_as_below_dqn", "Table 3; Sec. 4.2, conclusion 3",
               "TAM's average AS is lower than DQN's (by 2.88 steps)",
               _versus(TAM_TABLE3, "AS", "TAM", ("DQN",), -1, {"scan": "average"})),
    _tam_claim("tam_beats_rta", "Table 7, Fig. 8",
               "TAM's best SR is higher than RTA's (0.84 against 0.79)",
               _versus(TAM_TABLE7, "SR", "TAM", ("RTA",), +1, {**SR_AVERAGE, "selection": "best"})),
    _tam_claim("tam_as_below_rta", "Table 7; Sec. 4.3",
               "the AS of TAM's best test is smaller than RTA's (18.34 against 18.38)",
               _versus(TAM_TABLE7, "AS", "TAM", ("RTA",), -1, {**SR_AVERAGE, "selection": "best"})),
    _tam_claim("tam_trains_faster", "Sec. 4.3, Fig. 8",
               f"TAM reaches after 5 x {TAM_EVERY} learning steps an SR (0.8) above the best RTA reaches "
               f"(0.79, after 27 x {TAM_EVERY})",
               (Comparison(TAM_TABLE7, "SR", ("TAM", {"step": 5 * TAM_EVERY}), ("RTA", {"selection": "best"}), +1,
                           SR_AVERAGE),)),
    _tam_claim("tam_more_positive_transitions", "Fig. 7",
               "TAM learns from a larger share of positive transitions than RTA (the direction is judged; the "
               "paper's sizes, PTPB > 0.2 against about 0.05, are not)",
               _versus(TAM_FIG7, "PTPB", "TAM", ("RTA",), +1, {"step": 201})),
    Claim("tam_rgb_beats_depth", "TAM", "Table 6",
          "rgb+box gives a higher SR than depth+box",
          (Comparison(TAM_TABLE6, "SR", ("TAM", {"state_space": "rgb+box"}), ("TAM", {"state_space": "depth+box"}),
                      +1, SR_AVERAGE),)),
    Claim("tam_rgb_beats_rgbd", "TAM", "Table 6",
          "adding depth to rgb+box does not help: rgb+box beats rgb+depth+box",
          (Comparison(TAM_TABLE6, "SR", ("TAM", {"state_space": "rgb+box"}),
                      ("TAM", {"state_space": "rgb+depth+box"}), +1, SR_AVERAGE),)),
    Claim("tam_rgb_lowest_as", "TAM", "Table 6; Sec. 4.3",
          "rgb+box has the best (lowest) AS of the three state spaces (18.33 against 23.00)",
          tuple(Comparison(TAM_TABLE6, "AS", ("TAM", {"state_space": "rgb+box"}), ("TAM", {"state_space": other}),
                           -1, SR_AVERAGE) for other in ("depth+box", "rgb+depth+box"))),
    Claim("tam_lower_oda_lowers_sr", "TAM", "Table 5",
          "a lower detector accuracy lowers SR (0.58 at ODA 0.7, 0.84 at 1.0)",
          (Comparison(TAM_TABLE5, "SR", ("TAM", {"oda": 1.0}), ("TAM", {"oda": 0.7}), +1,
                      {**SR_AVERAGE, "oda_reading": "test"}),),
          reading=Reading("D3.10", "ODA at test only (\"tested with different ODAs\")", "ODA in training and test",
                          (Comparison(TAM_TABLE5, "SR", ("TAM", {"oda": 1.0}), ("TAM", {"oda": 0.7}), +1,
                                      {**SR_AVERAGE, "oda_reading": "train_and_test"}),), printed=False)),
    Claim("tam_home_001_2_harder", "TAM", "Sec. 4.2, conclusion 2",
          "SR is lower in Home_001_2 than in Home_005_2 because that home is more complicated",
          untestable="the synthetic homes are rendered by this project; they do not copy the real homes' clutter"),
    Claim("tam_beats_state_of_the_art", "TAM", "Table 4",
          "TAM's SR (0.84) beats five published AOD methods (0.51-0.77)",
          untestable="those methods are not implemented here; their numbers come from other papers on real AVD"),
    # ------------------------------------------------------------------------------------ history
    Claim("history_ours_beats_rm", "history", "Table I",
          "Ours3's average SR at T = 16 is about 10% higher than RM's",
          _versus(HISTORY_TABLE1, "SR", "Ours3", ("RM",), +1, {"scan": "average"})),
    Claim("history_ours3_best_filling", "history", "Table I",
          "of the three fillings, Ours3 (copies of the closest step) has the best average SR",
          _versus(HISTORY_TABLE1, "SR", "Ours3", ("Ours1", "Ours2"), +1, {"scan": "average"})),
    Claim("history_beats_floors", "history", "Table I",
          "the learned policy beats Random and Forward",
          _versus(HISTORY_TABLE1, "SR", "Ours3", ("Random", "Forward"), +1, {"scan": "average"})),
    Claim("history_fewer_steps", "history", "Table II",
          "Ours3 completes the task in fewer steps (lower APL at T = 10) than RM, in known and unknown scenes",
          tuple(Comparison(HISTORY_TABLE2, "APL", ("Ours3", {}), ("RM", {}), -1, {"scenes": scenes})
                for scenes in ("known", "unknown"))),
    Claim("history_high_score", "history", "Table II; Sec. IV-C",
          f"... while ensuring a high score: Ours3's final score (of its successes) is not below RM's by "
          f"{SCORE_MARGIN:g} or more, in known and unknown scenes",
          tuple(Comparison(HISTORY_TABLE2, "score_given_success", ("Ours3", {}), ("RM", {}), +1, {"scenes": scenes},
                           margin=SCORE_MARGIN) for scenes in ("known", "unknown"))),
    Claim("history_known_vs_unknown", "history", "Fig. 3",
          "Ours1 does better in known scenes, Ours3 in unknown scenes",
          (Comparison(HISTORY_FIG3, "SR", ("Ours1", {}), ("Ours3", {}), +1, {"scenes": "known", "step": 16}),
           Comparison(HISTORY_FIG3, "SR", ("Ours3", {}), ("Ours1", {}), +1, {"scenes": "unknown", "step": 16}))),
    Claim("history_sr_improves_more", "history", "Fig. 3",
          "SR improves much more as the number of moves grows with Ours3, especially in unknown scenes (read: its "
          "SR gain from 1 to 16 moves beats RM's, Random's and Forward's in both scene kinds, and is larger in "
          "unknown than in known scenes)",
          tuple(Comparison(HISTORY_FIG3, "SR", ("Ours3", {}), (other, {}), +1, {"scenes": scenes, "step": 16},
                           minus={"step": 1})
                for scenes in ("known", "unknown") for other in ("RM", "Random", "Forward"))
          + (Comparison(HISTORY_FIG3, "SR", ("Ours3", {"scenes": "unknown"}), ("Ours3", {"scenes": "known"}), +1,
                        {"step": 16}, minus={"step": 1}),)),
    # -------------------------------------------------------------------------------------- GERMS
    Claim("germs_dql_random_sequential", "GERMS", "Fig. 7",
          "at a few steps DQL beats Random, and Random beats Sequential, on both arms",
          _both_arms(GERMS_FIG7, "accuracy", "DQL", "Random", +1, {"step": 3})
          + _both_arms(GERMS_FIG7, "accuracy", "Random", "Sequential", +1, {"step": 3})),
    Claim("germs_dql_highest_at_30", "GERMS", "Sec. 5",
          "DQL always has the highest accuracy of the three policies (here: at 30 steps)",
          _both_arms(GERMS_FIG7, "accuracy", "DQL", "Random", +1, {"step": GERMS_HORIZON})
          + _both_arms(GERMS_FIG7, "accuracy", "DQL", "Sequential", +1, {"step": GERMS_HORIZON})),
    Claim("germs_table2_left", "GERMS", "Table 2, Sec. 4",
          "left arm: DQL reaches 55% in 3 steps, Random in 18, Sequential not within 30",
          tuple(Comparison(GERMS_TABLE2, "steps_to_accuracy", ("DQL", {}), (other, {}), -1,
                           {"arm": "left", "level": 0.55}, missing_as=GERMS_HORIZON + 1)
                for other in ("Random", "Sequential"))),
    Claim("germs_table2_right", "GERMS", "Table 2, Sec. 4",
          "right arm: DQL reaches 58% in 3 steps, Random in 10, Sequential not within 30",
          tuple(Comparison(GERMS_TABLE2, "steps_to_accuracy", ("DQL", {}), (other, {}), -1,
                           {"arm": "right", "level": 0.58}, missing_as=GERMS_HORIZON + 1)
                for other in ("Random", "Sequential"))),
    Claim("germs_peak_not_reached", "GERMS", "Table 2, Sec. 4",
          f"the other two policies cannot reach DQL's peak accuracy within {GERMS_HORIZON} steps, on either arm "
          f"(per seed: each policy's best accuracy over steps 0-{GERMS_HORIZON})",
          _both_arms(GERMS_FIG7, "accuracy", "DQL", "Random", +1, {}, best_up_to=GERMS_HORIZON)
          + _both_arms(GERMS_FIG7, "accuracy", "DQL", "Sequential", +1, {}, best_up_to=GERMS_HORIZON)),
    Claim("germs_peak_levels", "GERMS", "Table 2, Sec. 5",
          "DQL peaks at 58% (left, 7 steps) and 62% (right, 10 steps)",
          untestable="absolute accuracies belong to real GERMS (136 objects, VGG beliefs); the synthetic set has "
                     "24 objects and other beliefs"),
    Claim("germs_game_length", "GERMS", "Sec. 3.2, Sec. 5",
          f"game plays of 10 and 20 moves in training make no significant difference to the accuracy (read: "
          f"DQL's accuracy at 3 and {GERMS_HORIZON} steps within {ACCURACY_MARGIN:g} of the 5-move training's, "
          f"both arms)",
          tuple(Comparison(experiment, "accuracy", ("DQL", {}), ("DQL", {}), 0, {"arm": arm, "step": step},
                           margin=ACCURACY_MARGIN, b_experiment=GERMS_FIG7)
                for experiment in GERMS_GAME_LENGTHS.values() for arm in ("left", "right")
                for step in (3, GERMS_HORIZON))),
)
