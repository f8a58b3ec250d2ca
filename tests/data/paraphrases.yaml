# Paraphrase benchmark for query localisation (`singer bench semantics`, tests/semantics/test_paraphrases.py).
#
# Written before any number of the decision rule was chosen, the way a new user would phrase a request
# after looking at the scene: everyday synonyms, British and American words and spellings, descriptions by
# colour or use, and the words people wrap around a target ("the", "please fly to", "take me to").
#
# located: each query must locate the object carrying `label` in `scene` (conf/scene/<scene>.yaml).
#   kind: synonym | spelling (British/American or one word vs two) | colour | use | polite (wrapper words)
# must_fail: each query must fail with one clear line, no goal chosen.
#   why: absent (names nothing in the scene) | ambiguous (two or more objects fit equally: the line must
#        list them) | negative (a structure the semantic rule never targets: wall, floor, ...)
#
# Held-out halves: numbers in conf/semantics/ are chosen on the `tune` scenes only (office, park, warehouse)
# and reported on both halves; donut_kitchen, living_room and courtyard are the held-out half.
tune_scenes: [office, park, warehouse]

located:
  # --- office -------------------------------------------------------------------------------------------
  - {scene: office, query: the couch, label: grey sofa, kind: synonym}
  - {scene: office, query: gray couch, label: grey sofa, kind: spelling}
  - {scene: office, query: marker board, label: whiteboard, kind: synonym}
  - {scene: office, query: dry-erase board, label: whiteboard, kind: synonym}
  - {scene: office, query: trash can, label: waste bin, kind: spelling}
  - {scene: office, query: rubbish bin, label: waste bin, kind: spelling}
  - {scene: office, query: litter bin, label: waste bin, kind: spelling}
  - {scene: office, query: the computer screen, label: computer monitor, kind: synonym}
  - {scene: office, query: please fly to the monitor, label: computer monitor, kind: polite}
  - {scene: office, query: notebook computer, label: laptop, kind: synonym}
  - {scene: office, query: water dispenser, label: water cooler, kind: synonym}
  - {scene: office, query: file cabinet, label: filing cabinet, kind: spelling}
  - {scene: office, query: conference table, label: meeting table, kind: synonym}
  - {scene: office, query: could you fly to the printer please, label: printer, kind: polite}
  - {scene: office, query: standing lamp, label: floor lamp, kind: synonym}
  - {scene: office, query: the bookcase, label: bookshelf, kind: synonym}
  - {scene: office, query: red easy chair, label: red armchair, kind: colour}
  - {scene: office, query: the tall houseplant, label: tall plant, kind: synonym}
  - {scene: office, query: dark office chair, label: black office chair, kind: colour}
  - {scene: office, query: the green seat, label: green chair, kind: colour}
  - {scene: office, query: red dining chair, label: red chair, kind: colour}
  - {scene: office, query: wooden writing desk, label: wooden desk, kind: use}
  - {scene: office, query: please fly to the white desk, label: white desk, kind: polite}
  - {scene: office, query: brown cardboard carton, label: cardboard box, kind: synonym}

  # --- park ---------------------------------------------------------------------------------------------
  - {scene: park, query: the water fountain, label: fountain, kind: synonym}
  - {scene: park, query: the oak, label: oak tree, kind: synonym}
  - {scene: park, query: the evergreen conifer, label: pine tree, kind: synonym}
  - {scene: park, query: a bench to sit on, label: park bench, kind: use}
  - {scene: park, query: litter bin, label: trash can, kind: spelling}
  - {scene: park, query: garbage bin, label: trash can, kind: spelling}
  - {scene: park, query: street light, label: lamp post, kind: synonym}
  - {scene: park, query: the lamppost, label: lamp post, kind: spelling}
  - {scene: park, query: take me to the picnic table, label: picnic table, kind: polite}
  - {scene: park, query: the shrub, label: bush, kind: synonym}
  - {scene: park, query: flowerbed, label: flower bed, kind: spelling}
  - {scene: park, query: the gravel walkway, label: gravel path, kind: synonym}
  - {scene: park, query: the ball, label: red ball, kind: synonym}
  - {scene: park, query: hedgerow, label: hedge, kind: synonym}

  # --- warehouse ----------------------------------------------------------------------------------------
  - {scene: warehouse, query: the green shelves, label: green storage rack, kind: colour}
  - {scene: warehouse, query: fork lift truck, label: forklift, kind: spelling}
  - {scene: warehouse, query: the lift truck, label: forklift, kind: synonym}
  - {scene: warehouse, query: the bare pallet, label: empty pallet, kind: synonym}
  - {scene: warehouse, query: the red drum, label: red barrel, kind: colour}
  - {scene: warehouse, query: blue drum, label: blue barrel, kind: colour}
  - {scene: warehouse, query: yellow oil drum, label: yellow barrel, kind: colour}
  - {scene: warehouse, query: step ladder, label: ladder, kind: synonym}
  - {scene: warehouse, query: the tool chest, label: tool cabinet, kind: synonym}
  - {scene: warehouse, query: work bench, label: workbench, kind: spelling}
  - {scene: warehouse, query: the work table, label: workbench, kind: use}
  - {scene: warehouse, query: safety cone, label: traffic cone, kind: synonym}
  - {scene: warehouse, query: please go to the cardboard box, label: cardboard box, kind: polite}

  # --- donut_kitchen (held out) -------------------------------------------------------------------------
  - {scene: donut_kitchen, query: doughnut, label: donut, kind: spelling}
  - {scene: donut_kitchen, query: fly to the doughnut please, label: donut, kind: polite}
  - {scene: donut_kitchen, query: the refrigerator, label: fridge, kind: synonym}
  - {scene: donut_kitchen, query: fridge freezer, label: fridge, kind: spelling}
  - {scene: donut_kitchen, query: garbage can, label: trash can, kind: spelling}
  - {scene: donut_kitchen, query: the bin, label: trash can, kind: spelling}
  - {scene: donut_kitchen, query: dustbin, label: trash can, kind: spelling}
  - {scene: donut_kitchen, query: houseplant, label: potted plant, kind: synonym}
  - {scene: donut_kitchen, query: kitchen worktop, label: kitchen counter, kind: spelling}
  - {scene: donut_kitchen, query: the countertop, label: kitchen counter, kind: synonym}
  - {scene: donut_kitchen, query: larder cupboard, label: pantry cabinet, kind: spelling}
  - {scene: donut_kitchen, query: the blue seat, label: blue chair, kind: colour}
  - {scene: donut_kitchen, query: wooden dining chair, label: wooden chair, kind: colour}
  - {scene: donut_kitchen, query: the tall stool, label: bar stool, kind: synonym}

  # --- living_room (held out) ---------------------------------------------------------------------------
  - {scene: living_room, query: the television, label: tv, kind: synonym}
  - {scene: living_room, query: television stand, label: tv stand, kind: synonym}
  - {scene: living_room, query: the carpet, label: rug, kind: synonym}
  - {scene: living_room, query: the couch, label: sofa, kind: synonym}
  - {scene: living_room, query: settee, label: sofa, kind: spelling}
  - {scene: living_room, query: easy chair, label: armchair, kind: synonym}
  - {scene: living_room, query: standing lamp, label: floor lamp, kind: synonym}
  - {scene: living_room, query: the bookcase, label: bookshelf, kind: synonym}
  - {scene: living_room, query: could you fly to the houseplant, label: potted plant, kind: polite}
  - {scene: living_room, query: the table we eat dinner at, label: dining table, kind: use}
  - {scene: living_room, query: the ball, label: red ball, kind: synonym}
  - {scene: living_room, query: white seat, label: white chair, kind: colour}
  - {scene: living_room, query: the high stool, label: bar stool, kind: synonym}
  - {scene: living_room, query: the cupboard, label: cabinet, kind: spelling}

  # --- courtyard (held out) -----------------------------------------------------------------------------
  - {scene: courtyard, query: the blue automobile, label: blue car, kind: colour}
  - {scene: courtyard, query: red vehicle, label: red car, kind: colour}
  - {scene: courtyard, query: safety cone, label: traffic cone, kind: synonym}
  - {scene: courtyard, query: the hydrant, label: fire hydrant, kind: synonym}
  - {scene: courtyard, query: the skip, label: dumpster, kind: spelling}
  - {scene: courtyard, query: streetlight, label: street lamp, kind: spelling}
  - {scene: courtyard, query: wooden seat, label: wooden bench, kind: synonym}
  - {scene: courtyard, query: the planter box, label: flower planter, kind: synonym}
  - {scene: courtyard, query: the little tree, label: small tree, kind: synonym}
  - {scene: courtyard, query: please fly to the cardboard carton, label: cardboard box, kind: polite}
  - {scene: courtyard, query: the short post, label: bollard, kind: synonym}

must_fail:
  # absent: names nothing in the scene (some unrelated, some close to a present object: hard negatives)
  - {scene: office, query: giraffe, why: absent}
  - {scene: office, query: the piano, why: absent}
  - {scene: office, query: fly to the helicopter, why: absent}
  - {scene: office, query: spaceship, why: absent}
  - {scene: park, query: the swimming pool, why: absent}
  - {scene: park, query: the playground slide, why: absent}
  - {scene: warehouse, query: the sailboat, why: absent}
  - {scene: warehouse, query: hello, why: absent}
  - {scene: donut_kitchen, query: the elephant, why: absent}
  - {scene: donut_kitchen, query: the microwave, why: absent}
  - {scene: living_room, query: the bathtub, why: absent}
  - {scene: living_room, query: the grand piano, why: absent}
  - {scene: courtyard, query: the bicycle, why: absent}
  - {scene: courtyard, query: the airplane, why: absent}
  - {scene: courtyard, query: go over there, why: absent}
  # ambiguous: several objects fit the words equally; the line must list them
  - {scene: office, query: the chair, why: ambiguous}
  - {scene: office, query: the desk, why: ambiguous}
  - {scene: office, query: houseplant, why: ambiguous}
  - {scene: warehouse, query: the barrel, why: ambiguous}
  - {scene: park, query: the tree, why: ambiguous}
  - {scene: courtyard, query: the car, why: ambiguous}
  - {scene: living_room, query: the table, why: ambiguous}
  - {scene: donut_kitchen, query: a chair, why: ambiguous}
  # negative: structure the rule never targets
  - {scene: office, query: the ceiling, why: negative}
  - {scene: warehouse, query: fly to the floor, why: negative}
