def write_report(store):
    return store.dir / "report"
