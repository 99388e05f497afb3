# Martian soil simulants (paper Table 2; METHOD.md §3). Bekker–Wong parameters.
# Each soil: c [Pa] cohesion; phi_deg internal friction angle, in (0, 90);
# n [-] sinkage exponent, > 0; kc [N/m^(n+1)] cohesive modulus; kphi [N/m^(n+2)] frictional modulus;
# shear_modulus_x_m / shear_modulus_y_m: Janosi–Hanamoto shear deformation moduli Kx, Ky [m], > 0;
# density_kgm3: bulk density rho [kg/m^3], > 0 (for bulldozing resistance).
soils:
  cloddy:
    c: 170.0
    phi_deg: 37.0
    n: 1.0
    kc: 1400.0
    kphi: 820000.0
    shear_modulus_x_m: 0.016
    shear_modulus_y_m: 0.016
    density_kgm3: 1550.0
  mixed:   # mixed drift-cloddy
    c: 220.0
    phi_deg: 33.1
    n: 1.0
    kc: 1400.0
    kphi: 820000.0
    shear_modulus_x_m: 0.016
    shear_modulus_y_m: 0.016
    density_kgm3: 1350.0
  drift:
    c: 530.0
    phi_deg: 26.4
    n: 1.0
    kc: 1400.0
    kphi: 820000.0
    shear_modulus_x_m: 0.016
    shear_modulus_y_m: 0.016
    density_kgm3: 1150.0
  # Not in the paper: a hard, cohesive ground on which the wheels barely sink or slip,
  # used by tests and as a near-kinematic reference.
  hard:
    c: 50000.0
    phi_deg: 45.0
    n: 1.0
    kc: 1400.0
    kphi: 500000000.0
    shear_modulus_x_m: 0.0005
    shear_modulus_y_m: 0.0005
    density_kgm3: 2000.0
