"""Stage 2: the human-motion predictor Π_h (paper §"Human Motion Predictor").

Public API (the PPO stage codes against this)::

    from predictor import load_predictor, IncrementalPredictor, predictor_artifact
    model = load_predictor(artifact_or_path, device)   # eval-mode nn.Module; model.meta: context,
                                                       # max_objects, num_points, vocab, fps, ...
    inc = IncrementalPredictor(model, num_envs, device, dtype=torch.float32 | torch.bfloat16)
    inc.reset(env_ids)                                 # LongTensor indices or BoolTensor mask
    k_next = inc.step(keypoints[N,5,3], clouds[N,O,P,3], object_mask[N,O], label[N])  # [N,5,3]
    dec = FusedDecoder(model, num_envs, device, dtype, num_objects=O, cuda_graph=True)   # the same
                                                       # function, for the RL loop (bf16 KV cache, one graph)
    predictor_artifact(cfg) -> Artifact                # stages 1-2 for a predictor_train config

Modules: ``model`` (the network), ``incremental`` (ring-buffer decoding), ``fused`` (the RL loop's decode step), ``data`` (windows,
augmentation), ``fit`` (the training loop), ``evaluate`` / ``guidance`` (metrics vs baselines),
``artifact`` (the schema, writer and readers), ``build`` (the cached job), ``train`` (the command).
"""

from predictor.artifact import SCHEMA_VERSION, STAGE, load_predictor
from predictor.build import predictor_artifact
from predictor.fused import FusedDecoder
from predictor.incremental import IncrementalPredictor
from predictor.model import ModelConfig, Predictor, build_model

__all__ = ["load_predictor", "IncrementalPredictor", "FusedDecoder", "predictor_artifact", "Predictor", "ModelConfig",
           "build_model", "STAGE", "SCHEMA_VERSION"]
