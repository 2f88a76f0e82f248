"""Everything that talks to SUMO: sessions (libsumo/TraCI) and the highway simulation."""
