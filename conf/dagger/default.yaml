# DAgger rounds (singer_core.evaluation.dagger_params.DaggerParams): fly the current policy in the training targets,
# relabel every visited state with the tree expert (conf/expert/tree_expert.yaml), aggregate, retrain warm.
rounds: 0            # rounds after behaviour cloning; 0 = plain behaviour cloning (no DAgger nodes in the plan)
starts: 24           # flights per training target and round that become data (evaluation-like starts, own seed stream)
held_out: 4          # flights per training target and round by the policy alone (beta 0), not data: the round's goal rate
beta: [0.0]          # per round: share of control steps flown on the expert's command (last entry repeats; 1 = expert)
batch_size: 8        # flights flown in lockstep (one batched render per step)
epochs_history: 0    # epochs of the history stage per round, warm-started from the previous round
epochs_command: 10   # epochs of the command stage per round, warm-started from the previous round
# window length: the dataset's (dataset.window_s); every shard holds windows of one length
