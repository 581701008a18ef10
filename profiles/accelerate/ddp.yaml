# accelerate launch --config_file profiles/accelerate/ddp.yaml -m assemlm.cli sft
# Data-parallel SFT of the paper profile on one machine of 8 GPUs (DDP): every GPU holds the
# whole model, its gradients and optimizer state; the batch is split. What fits per GPU:
# python benchmarks/bench_sft_memory.py. --num_processes N for another count.
compute_environment: LOCAL_MACHINE
distributed_type: MULTI_GPU
num_machines: 1
num_processes: 8
machine_rank: 0
mixed_precision: bf16
dynamo_config: {}
downcast_bf16: 'no'
gpu_ids: all
rdzv_backend: static
same_network: true
main_training_function: main
use_cpu: false
