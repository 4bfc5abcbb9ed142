# The raw-tactile ResNet probe quoted in the README (session 5). Run it from a directory where
# results_run/ is the benchmark run of the README's results section:  python docs/probes/tactile_backbone.py
import torch
from tensordict import TensorDict
from vitacbullet.algorithms.checkpoint import load_policy
from vitacbullet.algorithms.encoders import ResNet18
td = TensorDict.load_memmap("results_run/demos/whiteboard_erasing/data")
sub = td[td["episode"] == 49]
i_air, i_press = 20, int(torch.nonzero(sub["privileged", "board_force"] > 2).flatten()[0])
for name in ["tactile_act", "vitacmotor"]:
    p = load_policy(f"results_run/runs/whiteboard_erasing/{name}").eval()
    bb, hw = p.backbones["tactile"], tuple(p.cfg.tactile_hw)
    def img(i):
        x = sub["tactile", "left"][i:i + 1].permute(0, 3, 1, 2).float() / 255
        return torch.nn.functional.interpolate(x, size=hw, mode="bilinear", antialias=True)
    with torch.no_grad():
        air, press = bb(img(i_air)), bb(img(i_press))
        noise, zeros = bb(torch.rand(1, 3, *hw)), bb(torch.zeros(1, 3, *hw))
    print(name, "scale", press.abs().mean().item(), "air-press", (air - press).abs().mean().item(),
          "noise-press", (noise - press).abs().mean().item(), "zeros-press", (zeros - press).abs().mean().item())
torch.manual_seed(0)
fresh = ResNet18(3, 16, "group").eval()
with torch.no_grad():
    a, b, c = fresh(torch.rand(1, 3, 60, 80)), fresh(torch.zeros(1, 3, 60, 80)), fresh(torch.rand(1, 3, 60, 80))
print("fresh", "scale", a.abs().mean().item(), "noise-noise", (a - c).abs().mean().item(), "noise-zeros", (a - b).abs().mean().item())
