# NECSA binning the raw observation entries (no random projection). On these games' 137-395-entry
# observations hardly any state recurs, so little is revised: kept to show why the projection is the default.
name: necsa_unprojected
mode: necsa
eps: 0.2
necsa:
  proj_dim: null
