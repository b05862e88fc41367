"""What each ``formation`` subcommand does (imported when it runs: ``formation.commands.deferred``)."""
