"""The H∞ game Riccati equation (6.111), one module per concept.

`care`: the verified solve (`solve_hinf_care`, `CareSolution`, `hinf_G`, `hinf_gain`,
`riccati_residual`); `rho_min`: the (6.80) Hamiltonian test and the bisection for ρ_min;
`per_tick`: `PerTickRiccatiSolver`, the controller's fast verified solve; `kernels` and
`small_eig`: its compiled Newton–Kleinman step and verification; `inputs`: the input checks
they share.
"""
