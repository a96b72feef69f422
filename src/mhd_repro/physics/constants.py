"""Physical constants, named and sourced once (CODATA 2018 exact SI values)."""

ELEMENTARY_CHARGE = 1.602176634e-19
"""e, C (exact, SI 2019)."""

AVOGADRO = 6.02214076e23
"""N_A, 1/mol (exact, SI 2019)."""

AIR_MOLAR_MASS = 28.9645e-3
"""Mean molar mass of dry air, kg/mol (US Standard Atmosphere 1976)."""

AIR_MOLECULE_MASS = AIR_MOLAR_MASS / AVOGADRO
"""m_air, kg: mean mass of one air molecule (N = rho / m_air)."""
