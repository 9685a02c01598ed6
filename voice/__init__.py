"""Voice and typed commands (issue 21; seed WH-36, EV-04, ER-05): the command language, its confirmation rules,
the executor of a parsed plan, and offline speech. Of the first-party code only :mod:`server.protocol` is
imported (docs/architecture.md): a sentence becomes the same bus commands a PDP key sends."""
