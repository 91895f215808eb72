# The reference i-MMD class PHEV (envs/vehicles/immd_phev.toml). Schema: VehicleConfig.
defaults:
  - /vehicle_schema@_here_   # the schema (phev_marl/train/config.py), stored outside the group: not an option
  - _self_

name: immd_phev               # a shipped vehicle name or the path of a vehicle TOML file
