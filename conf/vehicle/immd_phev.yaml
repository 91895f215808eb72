# The reference i-MMD class PHEV (envs/vehicles/immd_phev.toml). Schema: VehicleConfig.
defaults:
  - vehicle_schema
  - _self_

name: immd_phev               # a shipped vehicle name or the path of a vehicle TOML file
