"""PyPI's torchvision is built against CUDA torch; the reader venv has the CPU torch (PyPI's own
needs gigabytes of CUDA libraries). Its compiled ops then fail to load, which torchvision tolerates
except in two fake-tensor registrations that it makes unconditionally (torchvision::nms, ::qnms).
Declaring those two operators first lets `import torchvision` succeed; LeRobot's dataset code uses
only torchvision's transforms, never those ops. torchcodec (built for CPU torch) decodes the videos."""


def allow_cpu_torch() -> None:
    import torch

    try:
        import torchvision  # noqa: F401

        return
    except RuntimeError:
        pass
    lib = torch.library.Library("torchvision", "DEF")
    for op in ("nms", "qnms"):
        lib.define(f"{op}(Tensor dets, Tensor scores, float iou_threshold) -> Tensor")
    allow_cpu_torch.lib = lib  # the definitions live as long as the library object
