def flat_metadata(report):
    return {k: str(v) for k, v in report.items()}
