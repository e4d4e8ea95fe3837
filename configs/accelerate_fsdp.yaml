# accelerate's FSDP configuration for PatchWAM at paper scale (LeRobot's lerobot-train runs on accelerate):
#   accelerate launch --config_file configs/accelerate_fsdp.yaml --num_processes 16 "$(which lerobot-train)" \
#     --config_path=configs/paper_libero.json --output_dir=outputs/patchwam_libero
# Parameters, gradients and AdamW states are sharded over the processes (FULL_SHARD), one FSDP unit per
# FLUX.2 block; compute in bf16 with fp32 master weights; checkpoints are gathered into one file.
# Precision: lerobot-train sets accelerate's mixed precision from the policy's `dtype` (the paper
# preset's bfloat16), and accelerate turns it into FSDP's MixedPrecision(param, reduce, buffer = bf16)
# with the batch cast to bf16; no key of this file sets the reduce dtype. The policy therefore sets
# FSDP's policy itself when lerobot-train builds it (lerobot_patchwam/training/distributed.py): weights are
# gathered in bf16, gradients reduce-scattered in fp32, buffers kept in fp32 and the batch left uncast
# (the policy computes under its own autocast, with sigma and the targets in fp32). The line
# "FSDP: weights gathered in torch.bfloat16, gradients reduced in torch.float32" in the log says so.
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
mixed_precision: bf16
num_machines: 1
num_processes: 16
machine_rank: 0
main_training_function: main
rdzv_backend: static
same_network: true
use_cpu: false
fsdp_config:
  fsdp_version: 1
  fsdp_sharding_strategy: FULL_SHARD
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_transformer_layer_cls_to_wrap: Flux2TransformerBlock,Flux2SingleTransformerBlock
  fsdp_backward_prefetch: BACKWARD_PRE
  fsdp_forward_prefetch: false
  fsdp_state_dict_type: FULL_STATE_DICT
  fsdp_offload_params: false
  fsdp_sync_module_states: true
  fsdp_use_orig_params: true
  fsdp_cpu_ram_efficient_loading: false
  fsdp_activation_checkpointing: false
