# @package _global_
# Standard preset: between quick and paper, meant to run end to end on a 2-core CPU box in about an hour.
# 4 training scenes, 52 training queries (every object of those scenes but ground cover and what an evaluation split
# asks for), 5 branches x 9 randomised 2 s windows per tree (~2,300 windows, ~90k expert samples), evaluated on the
# SINGER paper's splits with 24 trials each:
#   easy: training scenes and queries; medium: training scenes, queries never trained on;
#   hard: an unseen scene (courtyard) with unseen queries; paraphrase: training queries asked in other words.
# Why so many targets: three a scene -> six (same samples) took the unseen courtyard (hard) from 4 % goal region to
# 50 %, and the unseen objects of the training scenes (medium) failed by flying past them (docs/flight.md, "Six
# targets a scene"): the variety of goals is the lever. Left out: medium's and hard's queries in every scene (the
# office's coffee table too), the living room's armchair (medium asks for the office's red armchair), and the floor
# covers (rug, flower bed, gravel path), which are no place to fly to.
queries:
  targets:
    - {scene: office, query: office chair}
    - {scene: office, query: potted plant}
    - {scene: office, query: whiteboard}
    - {scene: office, query: bookshelf}
    - {scene: office, query: water cooler}
    - {scene: office, query: printer}
    - {scene: office, query: wooden desk}
    - {scene: office, query: computer monitor}
    - {scene: office, query: white desk}
    - {scene: office, query: laptop}
    - {scene: office, query: black office chair}
    - {scene: office, query: filing cabinet}
    - {scene: office, query: grey sofa}
    - {scene: office, query: meeting table}
    - {scene: office, query: red chair}
    - {scene: office, query: green chair}
    - {scene: office, query: cardboard box}
    - {scene: office, query: waste bin}
    - {scene: office, query: floor lamp}
    - {scene: office, query: tall plant}
    - {scene: living_room, query: sofa}
    - {scene: living_room, query: tv}
    - {scene: living_room, query: floor lamp}
    - {scene: living_room, query: dining table}
    - {scene: living_room, query: bar stool}
    - {scene: living_room, query: red ball}
    - {scene: living_room, query: tv stand}
    - {scene: living_room, query: bookshelf}
    - {scene: living_room, query: potted plant}
    - {scene: living_room, query: wooden chair}
    - {scene: living_room, query: white chair}
    - {scene: living_room, query: cabinet}
    - {scene: warehouse, query: forklift}
    - {scene: warehouse, query: red barrel}
    - {scene: warehouse, query: ladder}
    - {scene: warehouse, query: workbench}
    - {scene: warehouse, query: traffic cone}
    - {scene: warehouse, query: tool cabinet}
    - {scene: warehouse, query: storage rack}
    - {scene: warehouse, query: green storage rack}
    - {scene: warehouse, query: wooden pallet}
    - {scene: warehouse, query: cardboard box}
    - {scene: warehouse, query: empty pallet}
    - {scene: warehouse, query: yellow barrel}
    - {scene: park, query: fountain}
    - {scene: park, query: park bench}
    - {scene: park, query: picnic table}
    - {scene: park, query: trash can}
    - {scene: park, query: oak tree}
    - {scene: park, query: bush}
    - {scene: park, query: pine tree}
    - {scene: park, query: red ball}
planner:
  iterations: 2000
  branches:
    num_branches: 5  # 4 -> 5 (90k expert samples): medium 33 -> 75 % goal, easy 54 -> 71 % with train.seed 0; seed 1
                     # gave 21 and 46 %, inside one config's seed spread (docs/flight.md, twelfth session)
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
                     # the second round (docs/flight.md); medium and hard did not move
  starts: 3          # flights per training target (156 a round, ~30k expert labels; 4 a target of 12 targets gave easy
                     # 38 %, 12 gave 71 %: what counts is flights in all)
  held_out: 1        # the round's own goal rate: one flight per target, 52 in all
