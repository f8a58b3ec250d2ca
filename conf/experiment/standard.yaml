# @package _global_
# Standard preset: between quick and paper, meant to run end to end on a 2-core CPU box in about an hour.
# 4 training scenes, 24 training queries (6 objects a scene), 8 branches x 9 randomised 2 s windows per tree
# (~1,700 windows, ~67k expert samples), evaluated on the SINGER paper's splits with 24 trials each:
#   easy: training scenes and queries; medium: training scenes, queries never trained on;
#   hard: an unseen scene (courtyard) with unseen queries; paraphrase: training queries asked in other words.
# Six targets a training scene rather than three, with the same samples in all (half the branches a tree): on one
# fresh run each the unseen courtyard (hard) went from 4 % goal region and 96 % collision or out of bounds to 50 / 46,
# easy and medium stayed within the run-to-run spread (docs/flight.md, "Six targets a scene"). None is an object an
# evaluation split asks for in that scene.
queries:
  targets:
    - {scene: office, query: office chair}
    - {scene: office, query: potted plant}
    - {scene: office, query: whiteboard}
    - {scene: office, query: bookshelf}
    - {scene: office, query: water cooler}
    - {scene: office, query: printer}
    - {scene: living_room, query: sofa}
    - {scene: living_room, query: tv}
    - {scene: living_room, query: floor lamp}
    - {scene: living_room, query: dining table}
    - {scene: living_room, query: bar stool}
    - {scene: living_room, query: red ball}
    - {scene: warehouse, query: forklift}
    - {scene: warehouse, query: red barrel}
    - {scene: warehouse, query: ladder}
    - {scene: warehouse, query: workbench}
    - {scene: warehouse, query: traffic cone}
    - {scene: warehouse, query: tool cabinet}
    - {scene: park, query: fountain}
    - {scene: park, query: park bench}
    - {scene: park, query: picnic table}
    - {scene: park, query: trash can}
    - {scene: park, query: oak tree}
    - {scene: park, query: bush}
planner:
  iterations: 2000
  branches:
    num_branches: 8
randomization:
  rollouts_per_branch: 9
runner:
  branches_per_batch: 8
train:
  epochs_history: 8
  epochs_command: 10
  batch_size: 128
  lr: 1.0e-3
  vision_input_pool: 2
  cpu_threads: 2
eval:
  trials_per_split: 24
  batch_size: 8
  duration_s: 12.0
  splits:
    - name: easy
      targets:
        - {scene: office, query: office chair}
        - {scene: living_room, query: sofa}
        - {scene: warehouse, query: forklift}
        - {scene: park, query: park bench}
    - name: medium
      targets:
        - {scene: office, query: red armchair}
        - {scene: living_room, query: coffee table}
        - {scene: warehouse, query: blue barrel}
        - {scene: park, query: lamp post}
    - name: hard
      targets:
        - {scene: courtyard, query: fire hydrant}
        - {scene: courtyard, query: dumpster}
        - {scene: courtyard, query: wooden bench}
        - {scene: courtyard, query: street lamp}
    - name: paraphrase
      targets:
        - {scene: office, query: the desk chair}     # easy's targets, asked in other words
        - {scene: living_room, query: couch}
        - {scene: warehouse, query: the fork-lift}
        - {scene: park, query: the garden bench}
dagger:
  rounds: 2          # two rounds on the policy's own flights: on fixed trials easy 58 -> 83 %, collisions 33 -> 17 % over
                     # one round (docs/flight.md); medium and hard did not move
  starts: 6          # flights per training target (144 in all, ~25k expert labels; 4 a target of 12 targets gave easy 38 %,
                     # 12 gave 71 %)
  held_out: 2        # the round's own goal rate, per target
