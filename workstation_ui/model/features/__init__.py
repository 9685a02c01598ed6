"""The station's feature models, one a module: each holds its state and owns its PDP action kinds
(:mod:`workstation_ui.model.actions`); :mod:`workstation_ui.model.registry` collects them."""
