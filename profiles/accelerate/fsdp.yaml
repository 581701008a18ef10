# accelerate launch --config_file profiles/accelerate/fsdp.yaml -m assemlm.cli sft
# Fully sharded SFT of the paper profile on 8 GPUs (FSDP 2): parameters, gradients and
# optimizer state sharded over the GPUs, each decoder layer and vision block its own unit.
# fsdp_reshard_after_forward: false keeps the parameters gathered between forward and
# backward (DeepSpeed ZeRO-2's trade: less communication, more memory).
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
num_machines: 1
num_processes: 8
machine_rank: 0
mixed_precision: bf16
downcast_bf16: 'no'
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
fsdp_config:
  fsdp_version: 2
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_transformer_layer_cls_to_wrap: Qwen3VLTextDecoderLayer,Qwen3VLVisionBlock
  fsdp_reshard_after_forward: true
  fsdp_state_dict_type: FULL_STATE_DICT
  fsdp_cpu_ram_efficient_loading: false
  fsdp_offload_params: false
  fsdp_activation_checkpointing: false
