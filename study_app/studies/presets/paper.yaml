# The protocol of Laplaza et al., "Body Gesture Recognition to Control a Social Robot":
# within-subject, two conditions in counterbalanced order, the six commands in random order per block,
# the Kirby-based questionnaire after each condition.
slug: paper
title: Body gestures vs remote controller (Laplaza et al.)
description: >
  Each participant commands the robot in two conditions: with natural body gestures (a hidden wizard,
  helped by the gesture model, executes them) and with a remote controller. Condition order is
  counterbalanced (AB/BA in permuted blocks); the six tasks are given in a random order in each block.
# No seed: every study made from this preset draws its own (shown on the study page, editable until
# the first participant is allocated). A design file that states `seed: N` keeps N.
planned_participants: 16
conditions:
  - code: gestures
    label: Body gestures (Wizard-of-Oz)
    control_mode: wizard
  - code: remote
    label: Remote controller
    control_mode: remote
tasks:
  - {code: move_closer, prompt: Order the robot to move closer., command: move_closer}
  - {code: move_away, prompt: Order the robot to move away., command: move_away}
  - {code: turn_right, prompt: Order the robot to turn to the right., command: turn_right}
  - {code: turn_left, prompt: Order the robot to turn to the left., command: turn_left}
  - {code: look_up, prompt: Order the robot to look up., command: look_up}
  - {code: look_down, prompt: Order the robot to look down., command: look_down}
instruments:
  after_each_block: [kirby_hri]
  end: [demographics]
analysis:
  padjust: bonf
  alpha_threshold: 0.7
  ss_type: 3  # mixed ANOVA sums of squares: 3 (SPSS, JASP, afex) or 2
  between: order
