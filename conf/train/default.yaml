# Two-stage imitation learning of SV-Net (singer_core.policy.train.TrainParams; the network's keys, history_steps ..
# command_hidden and dropout, are singer_core.policy.svnet.SVNetArch's, which TrainParams inherits).
epochs_history: 30        # epochs of stage 1: history encoder regresses theta = (mass, k_th)
epochs_command: 30        # epochs of stage 2: vision + command head regress the expert's commands
batch_size: 64            # samples per Adam step
lr: 1.0e-4                # Adam learning rate
weight_decay: 0.0         # Adam L2 weight decay
dropout: 0.1              # dropout in the vision MLP and the command head
val_fraction: 0.2         # share of trajectories held out for validation (split by trajectory)
split_level: rollout      # one trajectory = one rollout ("branch" keeps a branch's rollouts together)
seed: 0                   # torch/numpy seed: init, shuffling, dropout, split
max_batches_per_epoch: null  # cap on Adam steps per epoch (smoke runs); null = whole epoch
cpu_threads: null         # torch threads while training; null = torch default (1 avoids thrash on small CPUs)
channels_last: true       # vision CNN in channels-last memory format (same outputs, ~1.5x faster on CPU)
data_on_device: true      # CUDA only: item tables on the GPU (false: pinned host memory, async batch copies)
aux_goal_weight: 0.0      # stage 2: weight of a linear probe on the vision feature regressing the target's body-frame
                          # position (training only; the policy and its ONNX are unchanged); 0 = off
lr_schedule: constant     # constant | cosine: each stage decays the rate from lr to 0 over its Adam steps
ema_decay: 0.0            # > 0: validate, pick and save a moving average of the weights (decay per Adam step); 0 = off
history_steps: 5          # past steps in the history window (15 values each -> 75 inputs)
history_hidden: [64, 32]  # history encoder MLP widths
latent_dim: 8             # history latent width
vision_input_pool: 1      # average-pool the heatmap by this factor before the CNN (2: a quarter of the CNN cost)
vision_stem: 16           # channels of the stride-2 stem convolution
vision_fire: [32, 64]     # output channels of each maxpool + 2 fire-module stage
vision_pool: [3, 4]       # rows, cols of the average-pooled feature grid
vision_hidden: [512, 256] # vision MLP widths (CNN features + altitude + attitude in)
vision_dim: 128           # vision feature width
command_hidden: [100, 100]  # command head MLP widths
