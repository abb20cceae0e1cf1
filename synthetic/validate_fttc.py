"""Regenerate the numbers of docs/validation/fttc.md (FTTC: displacements -> tractions).

Usage::

    python synthetic/validate_fttc.py [--samples ../shared/samples]
        [--figures docs/validation/figures]

1. Half-space: tractions of known loads, their exact displacement computed in real
   space (tfminfer.fttc.halfspace_displacements: the closed-form integral of the
   Boussinesq-Cerruti solution over each element, no Fourier kernel), inverted back
   without regularisation, on grids refined at a fixed field of view.
2. Finite thickness: the compliances of the closed-form kernel against a numerical
   solution of Navier's equations in the bonded layer (scipy solve_bvp), and the
   thin-layer and thick-layer limits.
3. The weight choice (GCV, Bayesian evidence) against the best weight in hindsight.
4. The two real samples (not shipped: read from --samples): the ImageJ FTTC plugin's
   Traction_PIV1.txt and pyTFM's 05tx/05ty.npy, recomputed with the same settings.

Runs in about 10 s on 2 cores. Seeds are fixed; the output is deterministic.
"""

from __future__ import annotations

import argparse
import math
import re
import warnings
from pathlib import Path

import numpy as np
from scipy.integrate import solve_bvp

from tfminfer.fttc import (
    WeightWarning,
    _eigen_compliances,
    _Gel,
    displacements_from_traction,
    halfspace_displacements,
    traction_from_displacements,
)
from tfminfer.io import read_displacements, read_traction
from tfminfer.traction import TractionField

E, NU = 1.0e4, 0.45  # a soft polyacrylamide gel [Pa]
FOV = 64.0  # field of view [um]


def rel_l2(t: TractionField, tx: np.ndarray, ty: np.ndarray, region=np.s_[:, :]) -> float:
    num = np.sum((t.tx - tx)[region] ** 2 + (t.ty - ty)[region] ** 2)
    return float(np.sqrt(num / np.sum(tx[region] ** 2 + ty[region] ** 2)))


def load(h: float, kind: str) -> TractionField:
    """Known tractions on an FOV x FOV grid of step h [um] (Pa)."""
    n = int(round(FOV / h))
    c = (np.arange(n) + 0.5) * h
    x, y = np.meshgrid(c - FOV / 2, c - FOV / 2)
    if kind == "gaussian":  # a contractile spot of width 4 um, zero net force and torque
        g = np.exp(-(x**2 + y**2) / (2 * 4.0**2))
        tx, ty = -100 * x / 4 * g, -100 * y / 4 * g
    elif kind == "patches":  # two 8 um squares pulling toward each other (edges on elements)
        tx = np.where((np.abs(x + 8) < 4) & (np.abs(y) < 4), 100.0, 0.0)
        tx -= np.where((np.abs(x - 8) < 4) & (np.abs(y) < 4), 100.0, 0.0)
        ty = np.zeros_like(tx)
    else:  # a point load: one element of 1 kPa at the centre, its opposite 16 um away
        tx = np.zeros((n, n))
        ty = np.zeros((n, n))
        tx[n // 2, n // 2] = 1000.0
        tx[n // 2, n // 2 + int(round(16 / h))] = -1000.0
    return TractionField.from_grid(tx, ty, element_size=h, length_unit="um", traction_unit="Pa")


def halfspace_section(figures: dict) -> None:
    print("## 1. Half-space: known loads, real-space displacements, inverted back (weight 0)\n")
    print("| load | h [um] | grid | rel. L2 error, whole field | rel. L2 error, central half |")
    print("|---|---|---|---|---|")
    for kind in ("gaussian", "patches"):
        for h in (4.0, 2.0, 1.0, 0.5, 0.25):
            t = load(h, kind)
            u = halfspace_displacements(t, young=E, poisson=NU)
            r = traction_from_displacements(u, young=E, poisson=NU, weight=0.0)
            n = t.shape[0]
            q = np.s_[n // 4: 3 * n // 4, n // 4: 3 * n // 4]
            whole, inner = rel_l2(r, t.tx, t.ty), rel_l2(r, t.tx, t.ty, q)
            figures.setdefault("convergence", []).append((kind, h, whole, inner))
            print(f"| {kind} | {h:g} | {n}² | {whole:.4f} | {inner:.2e} |")
    print("\nPoint loads (one element of 1 kPa and its opposite 16 um away): force recovered "
          "within 3 um of the loaded element [nN]\n")
    print("| h [um] | exact | recovered | rel. error |")
    print("|---|---|---|---|")
    for h in (2.0, 1.0, 0.5):
        t = load(h, "point")
        u = halfspace_displacements(t, young=E, poisson=NU)
        r = traction_from_displacements(u, young=E, poisson=NU, weight=0.0)
        n = t.shape[0]
        w = int(round(3 / h))
        win = np.s_[n // 2 - w: n // 2 + w + 1, n // 2 - w: n // 2 + w + 1]
        exact = t.forces()[..., 0][win].sum()
        got = r.forces()[..., 0][win].sum()
        print(f"| {h:g} | {exact:.4f} | {got:.4f} | {abs(got - exact) / exact:.2e} |")
    print()


def layer_compliances(kh: float, nu: float) -> tuple[float, float]:
    """(g_par, g_perp) x E k of a layer of thickness H bonded to a rigid base, k = 1,
    from Navier's equations solved numerically in z (solve_bvp)."""
    mu = 1.0 / (2 * (1 + nu))
    lam = nu / ((1 + nu) * (1 - 2 * nu))
    m = lam + 2 * mu
    z = np.linspace(-kh, 0.0, 50)

    # in-plane displacement i U(z) e^{ikx} along k, vertical W(z) e^{ikx}, traction i e^{ikx}
    def rhs(_z, y):
        u, w, du, dw = y
        return np.vstack([du, dw, (m * u - (lam + mu) * dw) / mu, (mu * w + (lam + mu) * du) / m])

    def bc(bottom, top):
        return np.array([bottom[0], bottom[1], mu * (top[2] + top[1]) - 1.0,
                         -lam * top[0] + m * top[3]])

    par = solve_bvp(rhs, bc, z, np.zeros((4, z.size)), tol=1e-10, max_nodes=100_000)

    def rhs_sh(_z, y):  # the antiplane (shear) mode: mu (u'' - k^2 u) = 0
        return np.vstack([y[1], y[0]])

    def bc_sh(bottom, top):
        return np.array([bottom[0], mu * top[1] - 1.0])

    perp = solve_bvp(rhs_sh, bc_sh, z, np.zeros((2, z.size)), tol=1e-10, max_nodes=100_000)
    assert par.success and perp.success
    return float(par.sol(0.0)[0]), float(perp.sol(0.0)[0])


def finite_section() -> None:
    print("## 2. Finite thickness: closed-form kernel vs Navier's equations solved in the layer\n")
    print("| ν | kH | g∥·Ek numerical | closed form | rel. diff. | g⊥·Ek numerical | "
          "closed form | rel. diff. |")
    print("|---|---|---|---|---|---|---|---|")
    worst = 0.0
    for nu in (0.3, 0.45, 0.49):
        for kh in (0.05, 0.3, 1.0, 3.0, 10.0):
            gp, gq = layer_compliances(kh, nu)
            a, b = _eigen_compliances(np.array([1.0]), _Gel(1.0, nu, kh))
            da, db = abs(gp - a[0]) / a[0], abs(gq - b[0]) / b[0]
            worst = max(worst, da, db)
            print(f"| {nu} | {kh:g} | {gp:.10f} | {a[0]:.10f} | {da:.1e} | {gq:.10f} | "
                  f"{b[0]:.10f} | {db:.1e} |")
    print(f"\nLargest relative difference: {worst:.1e}.\n")
    print("Limits (ν = 0.49): g·E k / (2(1+ν)) -> kH (thin layer, u = H t / μ) and -> "
          "(1 - ν, 1) (half-space):\n")
    print("| kH | g∥ / (H/μ) | g⊥ / (H/μ) | g∥ / g∥(half-space) | g⊥ / g⊥(half-space) |")
    print("|---|---|---|---|---|")
    nu = 0.49
    for kh in (1e-3, 1e-2, 1.0, 10.0, 30.0):
        a, b = _eigen_compliances(np.array([1.0]), _Gel(1.0, nu, kh))
        thin = 2 * (1 + nu) * kh  # H / mu with E = k = 1
        half = 2 * (1 + nu)
        print(f"| {kh:g} | {a[0] / thin:.6f} | {b[0] / thin:.6f} | "
              f"{a[0] / ((1 - nu) * half):.6f} | {b[0] / half:.6f} |")
    print()


def weight_section() -> None:
    print("## 3. Choosing the weight: GCV and Bayesian evidence vs the best weight in "
          "hindsight\n")
    print("| tractions | noise (of std u) | weight | λ [m/Pa] | rel. L2 error |")
    print("|---|---|---|---|---|")
    rng = np.random.default_rng(20260513)
    n = 128
    cases = {"white (the prior's model)": rng.standard_normal((2, n, n)) * 100}
    smooth = load(FOV / n, "gaussian")
    cases["smooth spot (4 um)"] = np.stack([smooth.tx, smooth.ty])
    for name, (tx, ty) in cases.items():
        t = TractionField.from_grid(tx, ty, element_size=FOV / n, length_unit="um",
                                    traction_unit="Pa")
        u = displacements_from_traction(t, young=E, poisson=NU, pad=False)
        scale = float(np.std(u.ux))
        for noise in (0.05, 0.2):
            ux = u.ux + noise * scale * rng.standard_normal((n, n))
            uy = u.uy + noise * scale * rng.standard_normal((n, n))
            un = type(u).from_grid(ux, uy, element_size=u.element_size, length_unit="um")
            grid = np.logspace(-13, -8, 26)
            errs = [rel_l2(traction_from_displacements(un, young=E, poisson=NU, weight=w,
                                                       pad=False), tx, ty) for w in grid]
            best = int(np.argmin(errs))
            print(f"| {name} | {noise:g} | best of 26 | {grid[best]:.2e} | {errs[best]:.4f} |")
            for kind in ("gcv", "bayes", "lcurve"):
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always", WeightWarning)
                    r = traction_from_displacements(un, young=E, poisson=NU, weight=kind,
                                                    pad=False)
                flag = " (at the search bound: warned)" if caught else ""
                print(f"| {name} | {noise:g} | {kind} | {r.metadata['weight_m_per_Pa']:.2e} | "
                      f"{rel_l2(r, tx, ty):.4f}{flag} |")
    print()


def imagej_emulation(u, young: float, nu: float, lam: float) -> TractionField:
    """The ImageJ FTTC plugin's algorithm as its source describes it, mode by mode in SI
    units: no padding, k = 0 dropped, (G^T G + lam^2 I)^-1 G^T u, the off-diagonal of G
    dropped on column nCol/2 + 1 and row nRow/2 + 1 (when that is an integer), real part."""
    ny, nx = u.shape
    d = u.element_size * 1e-6
    uf = np.fft.fft2(u.ux * 1e-6)
    vf = np.fft.fft2(u.uy * 1e-6)
    kx = 2 * np.pi * np.fft.fftfreq(nx, d)
    ky = 2 * np.pi * np.fft.fftfreq(ny, d)
    txf = np.zeros_like(uf)
    tyf = np.zeros_like(vf)
    for j in range(ny):
        for i in range(nx):
            if i == 0 and j == 0:
                continue
            k = math.hypot(kx[i], ky[j])
            off = 0.0 if (i == nx / 2 + 1 or j == ny / 2 + 1) else -nu * kx[i] * ky[j]
            diag = ((1 - nu) * k * k + nu * ky[j] ** 2, (1 - nu) * k * k + nu * kx[i] ** 2)
            g = 2 * (1 + nu) / (young * k**3) * np.array([[diag[0], off], [off, diag[1]]])
            txf[j, i], tyf[j, i] = np.linalg.solve(g.T @ g + lam**2 * np.eye(2),
                                                   g.T @ np.array([uf[j, i], vf[j, i]]))
    return TractionField(x=u.x, y=u.y, tx=np.fft.ifft2(txf).real, ty=np.fft.ifft2(tyf).real,
                         element_size=u.element_size, length_unit="um", traction_unit="Pa")


def samples_section(samples: Path, figures: dict) -> None:
    print("## 4. Real samples, recomputed with the settings of the program that made them\n")
    mdck = samples / "mdck_monolayer_tfm"
    params = (mdck / "FTTCparameters_PIV1.txt").read_text()

    def value(key: str) -> float:
        return float(re.search(rf"{re.escape(key)}[^:]*:\s*([0-9.eE+-]+)", params).group(1))

    young, lam, nu = value("Young's Modulus"), value("Regularization factor"), value("Poisson")
    pixel_um = value("pixel size") * 1e6  # the plugin records metres
    u = read_displacements(mdck / "PIV1.txt", units="px", pixel_size=pixel_um)
    ref = read_traction(mdck / "Traction_PIV1.txt", pixel_size=pixel_um)
    print(f"ImageJ FTTC plugin (E = {young:g} Pa, ν = {nu}, λ = {lam:g} m/Pa, pixel "
          f"{pixel_um:g} µm, grid {u.shape}, step {u.element_size:g} µm):\n")
    print("| settings | rel. L2 vs Traction_PIV1.txt |")
    print("|---|---|")
    runs = {
        "as the plugin: pad=False, drift=None, weight=λ": dict(pad=False, weight=lam),
        "tfminfer defaults but λ: pad=True": dict(weight=lam),
        "pad=False, weight='gcv'": dict(pad=False, weight="gcv"),
        "pad=False, weight='lcurve'": dict(pad=False, weight="lcurve"),
        "pad=False, weight='bayes'": dict(pad=False, weight="bayes"),
    }
    for label, kw in runs.items():
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", WeightWarning)
            t = traction_from_displacements(u, young=young, poisson=nu, **kw)
        extra = ""
        if isinstance(kw["weight"], str):
            extra = f" (λ = {t.metadata['weight_m_per_Pa']:.2e}" + (
                ", at the search bound: warned)" if caught else ")")
        print(f"| {label}{extra} | {rel_l2(t, ref.tx, ref.ty):.4f} |")
        if label.startswith("as the plugin"):
            figures["imagej"] = (t, ref.tx, ref.ty)
    emulated = imagej_emulation(u, young, nu, lam)
    print(f"| a per-mode 2 x 2 solve that drops the off-diagonal of G on column nCol/2 + 1, as "
          f"the plugin does, instead of the Nyquist lines | "
          f"{rel_l2(emulated, ref.tx, ref.ty):.1e} |")
    print()
    col = samples / "pytfm_colony_KO05"
    table = {}
    for line in (col / "out.txt").read_text().splitlines():
        parts = line.split("\t")
        if len(parts) == 2:
            table[parts[0]] = parts[1]
    young, nu = float(table["young"]), float(table["sigma"])
    pixel_um, thick, fs = float(table["pixelsize"]), float(table["h"]), float(table["filter_size"])
    u = read_displacements(col / "05u.npy", units="px", pixel_size=pixel_um,
                           image_shape=(1984, 2026))
    ref_tx, ref_ty = np.load(col / "05tx.npy"), np.load(col / "05ty.npy")
    m = max(u.shape) + max(u.shape) % 2
    print(f"pyTFM ({table['TFM_mode']}, E = {young:g} Pa, ν = {nu}, H = {thick:g} µm, "
          f"Gaussian filter {fs:g} µm, pixel {pixel_um:g} µm, grid {u.shape}, step "
          f"{u.element_size:.4f} µm):\n")
    print("| settings | rel. L2 vs 05tx/05ty.npy |")
    print("|---|---|")
    runs = {
        f"as pyTFM: weight=0, drift='mean', pad=({m}, {m}), filter_sigma={fs:g}":
            dict(weight=0.0, drift="mean", pad=(m, m), filter_sigma=fs, thickness=thick),
        "the same with pad=True": dict(weight=0.0, drift="mean", filter_sigma=fs,
                                       thickness=thick),
        "the same as pyTFM but thickness=None (half-space)":
            dict(weight=0.0, drift="mean", pad=(m, m), filter_sigma=fs),
        "as pyTFM but no filter": dict(weight=0.0, drift="mean", pad=(m, m), thickness=thick),
    }
    for label, kw in runs.items():
        t = traction_from_displacements(u, young=young, poisson=nu, **kw)
        print(f"| {label} | {rel_l2(t, ref_tx, ref_ty):.2e} |")
        if label.startswith("as pyTFM:"):
            figures["pytfm"] = (t, ref_tx, ref_ty)
    print()


def draw(figures: dict, folder: Path) -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(5, 3.6), constrained_layout=True)
    for kind, marker in (("gaussian", "o"), ("patches", "s")):
        rows = [r for r in figures["convergence"] if r[0] == kind]
        hs = [r[1] for r in rows]
        ax.loglog(hs, [r[3] for r in rows], marker + "-", label=f"{kind}, central half")
        ax.loglog(hs, [r[2] for r in rows], marker + ":", label=f"{kind}, whole field")
    hs = sorted({r[1] for r in figures["convergence"]})
    ax.set_xticks(hs, [f"{h:g}" for h in hs])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("grid step h [µm] (field of view 64 µm)")
    ax.set_ylabel("relative L2 error of the tractions")
    ax.invert_xaxis()
    ax.legend(fontsize=7)
    ax.set_title("Half-space, exact real-space displacements inverted", fontsize=9)
    fig.savefig(folder / "fttc_convergence.png", dpi=120)
    plt.close(fig)
    panels = [k for k in ("imagej", "pytfm") if k in figures]
    if not panels:
        return
    fig, axes = plt.subplots(len(panels), 3, figsize=(10, 3.2 * len(panels)),
                             constrained_layout=True, squeeze=False)
    names = {"imagej": "ImageJ FTTC plugin", "pytfm": "pyTFM"}
    for row, key in zip(axes, panels, strict=True):
        t, rx, ry = figures[key]
        mine, ref = np.hypot(t.tx, t.ty), np.hypot(rx, ry)
        top = float(np.percentile(ref, 99.5))
        ext = t.extent
        kw = dict(origin="upper", extent=(ext[0], ext[1], ext[3], ext[2]), vmin=0, vmax=top)
        for ax, img, title in ((row[0], ref, f"{names[key]}: |t| [Pa]"),
                               (row[1], mine, "tfminfer, same settings: |t| [Pa]")):
            im = ax.imshow(img, cmap="magma", **kw)
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("x [µm]")
            fig.colorbar(im, ax=ax, shrink=0.8)
        diff = np.hypot(t.tx - rx, t.ty - ry)
        im = row[2].imshow(diff, cmap="viridis", origin="upper",
                           extent=(ext[0], ext[1], ext[3], ext[2]))
        row[2].set_title("|difference| [Pa]", fontsize=9)
        fig.colorbar(im, ax=row[2], shrink=0.8)
    fig.savefig(folder / "fttc_samples.png", dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=Path,
                        default=Path(__file__).resolve().parents[2] / "shared" / "samples")
    parser.add_argument("--figures", type=Path, default=None,
                        help="folder for fttc_convergence.png and fttc_samples.png")
    args = parser.parse_args(argv)
    figures: dict = {}
    halfspace_section(figures)
    finite_section()
    weight_section()
    if args.samples.is_dir():
        samples_section(args.samples, figures)
    else:
        print(f"(samples folder {args.samples} not found: section 4 skipped)")
    if args.figures is not None:
        draw(figures, args.figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
