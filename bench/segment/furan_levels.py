"""Where do the hand-made grain masks of furan-sand-ct put the grain boundary?

Calibrates the iso level of `grainbreak segment --iso-level F` (threshold at fraction F of the way
from the mean of Otsu's pore class to the mean of its grain class) on parts of the three full
slices that lie OUTSIDE the 192 x 192 crop the issue scores (held-out windows inside the sand
packing), so the level is not tuned on the scored pixels. Each window is median-filtered 3 x 3
(the 2D counterpart of the pipeline's 3^3 median), Otsu and its class means are taken from the
window's own histogram (as the pipeline takes them from the crop's), and the foreground accuracy
against the hand mask is printed for a range of levels. It also prints, for the scored crop
slices (for information only), which level would have been best there.

    bench/.venv/bin/python bench/segment/furan_levels.py [DATA_DIR]
"""
import sys

import numpy as np
from PIL import Image
from scipy import ndimage as ndi
from skimage.filters import threshold_otsu

DATA = sys.argv[1] if len(sys.argv) > 1 else "../shared/data/furan-sand-ct"
CROP = (slice(160, 352), slice(160, 352))
# 128 x 128 windows inside the packing, none overlapping the crop (y 160:352, x 160:352). (A
# fourth, y 330:458 x 40:168, reached outside the reconstructed circle, grey 0-2, and was dropped.)
WINDOWS = {
    "top": (slice(24, 152), slice(200, 328)),
    "bottom": (slice(360, 488), slice(160, 288)),
    "right": (slice(200, 328), slice(360, 488)),
}
LEVELS = np.round(np.arange(0.15, 0.651, 0.025), 3)


def load(name):
    return np.asarray(Image.open(f"{DATA}/full_slices/{name}"))


def class_means(v, t):
    return v[v <= t].mean(), v[v > t].mean()


def accuracy_by_level(grey, gt):
    med = ndi.median_filter(grey, size=3, mode="reflect")
    t_otsu = threshold_otsu(med)
    m0, m1 = class_means(med, t_otsu)
    acc = [float(((med > m0 + f * (m1 - m0)) == gt).mean()) for f in LEVELS]
    otsu_acc = float(((med > t_otsu) == gt).mean())
    # The level at which the grain fraction of the threshold equals the hand mask's.
    q = np.quantile(med, 1.0 - gt.mean())
    return acc, otsu_acc, (q - m0) / (m1 - m0), (t_otsu, m0, m1)


def load_slice(k):
    """Grey image (float) and hand mask (bool) of full slice CT00k, first channel only."""
    img = load(f"images_CT00{k}.png").astype(np.float64)
    gt = load(f"masks_gt_CT00{k}.png") > 0
    if img.ndim == 3:
        img = img[..., 0]
    if gt.ndim == 3:
        gt = gt[..., 0]
    return img, gt


def main():
    print("level      " + " ".join(f"{f:6.3f}" for f in LEVELS))
    held = []
    for k in range(1, 4):
        img, gt = load_slice(k)
        for name, w in WINDOWS.items():
            acc, oa, fq, (t, m0, m1) = accuracy_by_level(img[w], gt[w])
            held.append(acc)
            print(f"z{k-1} {name:12s}" + " ".join(f"{a:6.3f}" for a in acc)
                  + f"  otsu {oa:.3f} (t {t:.0f}, means {m0:.1f}/{m1:.1f}, gt fraction {gt[w].mean():.2f}, equal-fraction level {fq:.3f})")
    mean = np.mean(held, axis=0)
    best = LEVELS[int(np.argmax(mean))]
    print("held-out mean " + " ".join(f"{a:6.4f}" for a in mean) + f"  -> best level {best}")
    for k in range(1, 4):
        img, gt = load_slice(k)
        acc, oa, fq, (t, m0, m1) = accuracy_by_level(img[CROP], gt[CROP])
        print(f"z{k-1} crop (scored, info only) " + " ".join(f"{a:6.3f}" for a in acc)
              + f"  otsu {oa:.3f}, equal-fraction level {fq:.3f}")


if __name__ == "__main__":
    main()
