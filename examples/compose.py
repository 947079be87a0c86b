"""Compose components from Python: load the KMC plugin, run coarse steps, compare to the ODE.

    python examples/compose.py
"""

from coarseframe import CoarseTimestepper, Registry

registry = Registry()  # built-ins plus every installed plugin (entry-point group "coarseframe")
kmc = registry.create("timestepper", "no-oxidation-kmc", sites="200x200", realizations=50)
ode = registry.create("timestepper", "no-oxidation-ode")

with CoarseTimestepper(kmc, seed=42) as phi_kmc:
    phi_ode = CoarseTimestepper(ode)
    for theta, kr in [(0.2, 2.0), (0.49, 3.96), (0.95, 20.0)]:
        step = phi_kmc([theta], kr)
        reference = phi_ode([theta], kr).mean[0]
        print(f"theta={theta:.2f} kr={kr:5.2f}: KMC {step.mean[0]:.5f} ± {step.stderr[0]:.5f}, "
              f"ODE {reference:.5f}")
