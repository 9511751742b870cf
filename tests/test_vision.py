"""Diffusion Policy's hybrid-image observation encoder (evo_opt.policy.vision): its state-dict layout, the eval-time centre
crop, the spatial softmax's keypoints and the feature order, on weights and images the tests make themselves."""

import torch

from evo_opt.policy.vision import ObsEncoder, SpatialSoftmax, centre_crop

PUSHT_IMAGE = {"image": (3, 96, 96), "agent_pos": (2,)}
ROBOMIMIC_IMAGE = {"agentview_image": (3, 84, 84), "robot0_eye_in_hand_image": (3, 84, 84), "robot0_eef_pos": (3,),
                   "robot0_eef_quat": (4,), "robot0_gripper_qpos": (2,)}


def test_the_state_dict_is_diffusion_policy_s_layout():
    state = ObsEncoder(PUSHT_IMAGE, crop_shape=(84, 84)).state_dict()
    assert len(state) == 132  # 66 tensors of the trunk, pool and linear, each under two names
    shapes = {k: tuple(v.shape) for k, v in state.items()}
    p = "obs_nets.image."
    assert shapes[p + "backbone.nets.0.weight"] == (64, 3, 7, 7) and p + "backbone.nets.0.bias" not in shapes
    assert shapes[p + "backbone.nets.1.weight"] == (64,) and p + "backbone.nets.1.running_mean" not in shapes  # GroupNorm
    assert shapes[p + "backbone.nets.7.1.conv2.weight"] == (512, 512, 3, 3)
    assert {k.split(".")[4] for k in shapes if ".downsample." in k and k.startswith(p + "backbone")} == {"5", "6", "7"}
    assert shapes[p + "pool.nets.weight"] == (32, 512, 1, 1) and shapes[p + "pool.pos_x"] == (1, 9)
    assert shapes[p + "pool.temperature"] == (1,) and shapes[p + "nets.3.weight"] == (64, 64)
    assert state[p + "nets.0.nets.0.weight"].data_ptr() == state[p + "backbone.nets.0.weight"].data_ptr()  # held twice
    assert state[p + "nets.1.nets.weight"].data_ptr() == state[p + "pool.nets.weight"].data_ptr()
    norms = [m for m in ObsEncoder(PUSHT_IMAGE).modules() if isinstance(m, torch.nn.GroupNorm)]
    assert {(m.num_channels, m.num_groups) for m in norms} == {(64, 4), (128, 8), (256, 16), (512, 32)}
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in ObsEncoder(PUSHT_IMAGE).modules())


def test_features_are_each_image_s_centre_crop_through_its_core_then_relu_and_the_low_dim_keys_in_order():
    torch.manual_seed(0)
    encoder = ObsEncoder(ROBOMIMIC_IMAGE, crop_shape=(76, 76)).eval()
    obs = {k: torch.rand(3, *s) * 2 - 1 for k, s in ROBOMIMIC_IMAGE.items()}
    out = encoder(obs)
    assert out.shape == (3, 137) and encoder.output_dim == 137
    with torch.no_grad():
        agentview = torch.relu(encoder.obs_nets["agentview_image"](obs["agentview_image"][..., 4:80, 4:80]))
    assert torch.equal(out[:, :64], agentview) and (out[:, :128] >= 0).all()
    assert torch.equal(out[:, 128:], torch.cat([obs["robot0_eef_pos"], obs["robot0_eef_quat"], obs["robot0_gripper_qpos"]], 1))
    image = torch.arange(96 * 96.0).view(1, 1, 96, 96)
    assert centre_crop(image, 84, 84)[0, 0, 0, 0] == 6 * 96 + 6 and centre_crop(image, 76, 76).shape[-2:] == (76, 76)


def test_spatial_softmax_puts_each_keypoint_at_its_map_s_peak():
    pool = SpatialSoftmax(in_channels=2, height=3, width=3, num_kp=2)
    with torch.no_grad():
        pool.nets.weight.copy_(torch.eye(2).view(2, 2, 1, 1))
        pool.nets.bias.zero_()
    maps = torch.zeros(1, 2, 3, 3)
    maps[0, 0, 0, 2] = 100.0  # top row, right column: x = 1, y = -1
    maps[0, 1, 1, 0] = 100.0  # middle row, left column: x = -1, y = 0
    assert torch.allclose(pool(maps), torch.tensor([[[1.0, -1.0], [-1.0, 0.0]]]), atol=1e-6)
